"""Immediate feedback on each incision: peak and mean force, and steadiness against the reference.

Steadiness is how little the force changes: the incision's mean |df/dt| (normalised force per
second, over the cut) placed among the 207 reference incisions' (first 120 samples each); 100
means steadier than every reference incision. It is a per-incision proxy shown while cutting;
the trial's Smoothness feature comes from the fitted model once the trial is complete.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
from scipy import stats
from sqlalchemy.orm import Session

from forceskill import reference_data
from forceskill.analysis.metrics import force_metrics
from forceskill.services.access import Principal
from forceskill.services.trials import get_trial
from forceskill.storage.models import Incision

REFERENCE_WINDOW = 120


@cache
def reference_derivatives() -> np.ndarray:
    """Mean |df/dt| (normalised/s) of every reference incision, sorted."""
    dt = 1.0 / reference_data.SAMPLE_RATE_HZ
    values = [
        force_metrics(profile[None, :REFERENCE_WINDOW], dt).mean_abs_derivative
        for trial in reference_data.load_trials()
        for profile in trial.profiles
    ]
    return np.sort(np.array(values))


def _cut(values: list[float]) -> np.ndarray:
    """The incision up to its last non-zero sample (the segmenter pads the window with zeros)."""
    force = np.asarray(values, dtype=float)
    nonzero = np.flatnonzero(force)
    return force[: max(nonzero[-1] + 1, 2)] if nonzero.size else force[:2]


def incision_feedback(incision: Incision) -> dict[str, Any]:
    dt = 1.0 / incision.sample_rate_hz
    normalised = _cut(incision.force_normalised)
    derivative = force_metrics(normalised[None, :], dt).mean_abs_derivative
    newtons = _cut(incision.force_n) if incision.force_n is not None else None
    steadiness = 100.0 - stats.percentileofscore(reference_derivatives(), derivative, kind="mean")
    return {
        "index": incision.index,
        "side": incision.side.value,
        "excision_number": incision.excision_number,
        "duration_s": float(normalised.size * dt),
        "peak_n": float(newtons.max()) if newtons is not None else None,
        "mean_n": float(newtons.mean()) if newtons is not None else None,
        "peak_normalised": float(normalised.max()),
        "mean_abs_derivative_normalised_per_s": float(derivative),
        "steadiness_percentile": float(steadiness),
    }


def trial_feedback(session: Session, principal: Principal, trial_id: int) -> list[dict[str, Any]]:
    """Feedback on every incision of a trial the caller may read."""
    trial = get_trial(session, principal, trial_id)
    return [incision_feedback(i) for i in trial.incisions]
