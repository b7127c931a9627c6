"""Where the Viterbi regime path of a fitted trial switches, in force samples."""

from __future__ import annotations

import numpy as np

from forceskill.analysis.force_model import fit_force_model, regime_switches
from forceskill.analysis.maxwell import simulate_force

DT = 1 / 30


def _profiles(rises: list[int], drops: list[int]) -> np.ndarray:
    """Incisions cut at 0.2 cm/s that speed up to 1.0 cm/s at step `rise` and slow down again
    at step `drop` (virtual velocity with a little noise), as force (N) over 121 samples."""
    rng = np.random.default_rng(7)
    rows = []
    for rise, drop in zip(rises, drops, strict=True):
        v = np.full(120, 0.2)
        v[rise:drop] = 1.0
        rows.append(simulate_force(v + rng.normal(0, 0.02, v.size), DT).force)
    return np.array(rows)


def test_a_switch_is_placed_at_the_force_sample_where_the_new_regime_begins():
    profiles = _profiles(rises=[30, 45, 60], drops=[80, 90, 100])
    fit = fit_force_model(profiles, window=121, dt=DT)
    found = [(s.incision_row, s.sample, s.regime) for s in regime_switches(fit, profiles)]
    assert found == [
        (0, 30, "U"),
        (0, 80, "L"),
        (1, 45, "U"),
        (1, 90, "L"),
        (2, 60, "U"),
        (2, 100, "L"),
    ]


def test_a_trial_that_never_switches_has_no_switches():
    profiles = _profiles(rises=[0, 0, 0], drops=[120, 120, 120])
    profiles = np.vstack([profiles, _profiles(rises=[40, 50, 60], drops=[120, 120, 120])])
    fit = fit_force_model(profiles, window=121, dt=DT)
    rows = {s.incision_row for s in regime_switches(fit, profiles)}
    assert rows == {3, 4, 5}
