"""Where each incision switches velocity regime under a fitted model (Viterbi decoding).

The HMM's observations are virtual velocities, one per step between consecutive force samples
(``v[j]`` from sample ``j`` to ``j + 1``, :func:`~forceskill.analysis.maxwell.virtual_velocity`),
so a regime entered at step ``j`` is entered at force sample ``j``: the report seeks the video
there when a switch is clicked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceskill.analysis.force_model.fit_result import ForceModelFit
from forceskill.analysis.force_model.profiles import prepare_profiles
from forceskill.analysis.maxwell import virtual_velocity


@dataclass(frozen=True)
class RegimeSwitch:
    """The most probable regime path of one incision changes to ``regime`` at ``sample``."""

    incision_row: int
    sample: int
    regime: str


def regime_names(n_states: int) -> list[str]:
    """``L``/``U`` for two regimes (ordered by mean velocity), else 1..K."""
    return ["L", "U"] if n_states == 2 else [str(j + 1) for j in range(n_states)]


def regime_switches(fit: ForceModelFit, profiles: np.ndarray) -> list[RegimeSwitch]:
    """Every switch of the Viterbi regime path of each incision, in the fit's own terms.

    Parameters
    ----------
    fit : ForceModelFit
        The trial's fit; its ``settings`` (window, dt, stiffness, damping) say what it saw.
    profiles : ndarray, shape (n_incisions, n_samples)
        The profiles exactly as fitted (same order, same scale).

    Returns
    -------
    list of RegimeSwitch, by incision row then sample; samples index the profiles' rows.
    """
    settings = fit.settings
    force = prepare_profiles(profiles, settings["window"])
    velocity = virtual_velocity(force, settings["dt"], settings["stiffness"], settings["damping"])
    model = fit.to_hmmlearn()
    names = regime_names(fit.n_states)
    found = []
    for row, v in enumerate(velocity):
        _, path = model.decode(v[:, None], algorithm="viterbi")
        for step in np.flatnonzero(np.diff(path)) + 1:
            found.append(RegimeSwitch(row, int(step), names[int(path[step])]))
    return found
