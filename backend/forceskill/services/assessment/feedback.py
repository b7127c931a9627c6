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
from forceskill.services.accounts.access import Principal
from forceskill.services.catalog.trials import get_trial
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


SURGEON_ROLE = "surgeon"
BAND_PERCENTILES = (10.0, 90.0)


@cache
def surgeon_peak_band_normalised() -> tuple[float, float, int, tuple[str, ...]]:
    """(low, high, incisions, trials): the middle 80 % of the reference surgeons' peaks.

    Each incision's peak normalised force, over every incision of the reference cohort's
    surgeon trials; the 10th and 90th percentiles bound the band (robust to one odd cut).
    """
    trials = [t for t in reference_data.load_trials() if t.role == SURGEON_ROLE]
    peaks = np.concatenate([t.profiles.max(axis=1) for t in trials])
    low, high = np.percentile(peaks, BAND_PERCENTILES)
    return float(low), float(high), int(peaks.size), tuple(t.label for t in trials)


def target_band_n(reference_force_n: float) -> dict[str, Any]:
    """The surgeons' peak-force band in newtons for a trial with this reference force.

    Reference forces are normalised; a trial's newtons are ``normalised * reference_force_n``
    (the fixed force its profiles are normalised against), as everywhere else.
    """
    low, high, n, labels = surgeon_peak_band_normalised()
    return {
        "low": low * reference_force_n,
        "high": high * reference_force_n,
        "source": (
            f"reference cohort surgeons {', '.join(labels)}: 10th-90th percentile of {n} "
            f"incision peaks, times the trial's reference force {reference_force_n:g} N"
        ),
    }


def decimate(values: Any, limit: int = 400) -> list[float]:
    """At most ``limit`` points of a profile for display: each the maximum of its bin."""
    force = np.asarray(values, dtype=float)
    if force.size <= limit:
        return [float(v) for v in force]
    edges = np.linspace(0, force.size, limit + 1).astype(int)
    return [float(v) for v in np.maximum.reduceat(force, edges[:-1])]
