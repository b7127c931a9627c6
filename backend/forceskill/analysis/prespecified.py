"""A new trial's answer by the pre-specified predictor, with its CV+ interval beside the
constant's: what a page may show once the evidence (:mod:`forceskill.analysis.evidence`) has
judged the predictor on the reference.

- **Score**: :data:`~forceskill.analysis.evidence.PRESPECIFIED` (1-NN on Amplitude and
  Consistency) learnt on every rated reference trial, on the reference's own axes.
- **Interval** (CV+, Barber et al. 2021; jackknife+ with one trial per fold): for each rated
  trial ``i`` of fold ``k``, the new trial's prediction by the model learnt without fold ``k``
  (axes refit without it, as the evidence's folds are) and ``i``'s held-out error
  ``|y_i - mu_-k(x_i)|``, the same held-out predictions the evidence judged. The constant's
  interval is built the same way from the training means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from forceskill.analysis.assessment import coordinate_table
from forceskill.analysis.evidence import PRESPECIFIED, TrialInterval
from forceskill.analysis.experts import SCORE_RANGE, smoother_weights
from forceskill.analysis.features import (
    PARAMETER_NAMES,
    ReferenceTransform,
    fit_reference_transform,
)
from forceskill.analysis.inference import cv_plus


class NewTrialError(ValueError):
    """A new trial the pre-specified predictor cannot answer for, with the reason."""


@dataclass(frozen=True, eq=False)
class FoldAxes:
    """The reference's axes and those refit without each fold, with every reference trial's
    coordinates (n, d) on each, ``d`` the pre-specified predictor's features."""

    groups: np.ndarray  # (n,) each reference trial's fold
    full: ReferenceTransform
    full_points: np.ndarray  # (n, d)
    folds: tuple[ReferenceTransform, ...]
    fold_points: tuple[np.ndarray, ...]  # per fold (n, d)


def _points(transform: ReferenceTransform, parameters: np.ndarray) -> np.ndarray:
    table = coordinate_table(transform, parameters)
    return np.column_stack([table[name] for name in PRESPECIFIED.features])


def fold_axes(parameters: np.ndarray, groups: np.ndarray) -> FoldAxes:
    """Refit the axes on all reference trials (n, 8) and without each fold of ``groups`` (n,)."""
    p = np.asarray(parameters, dtype=float)
    g = np.asarray(groups, dtype=int)
    if p.ndim != 2 or p.shape[1] != len(PARAMETER_NAMES) or len(g) != len(p):
        raise NewTrialError(f"parameters (n, {len(PARAMETER_NAMES)}) and one fold per trial")
    full = fit_reference_transform(p)
    folds = tuple(fit_reference_transform(p[g != k]) for k in range(int(g.max()) + 1))
    return FoldAxes(g, full, _points(full, p), folds, tuple(_points(t, p) for t in folds))


def _nearest(points: np.ndarray, scores: np.ndarray, query: np.ndarray) -> float:
    weights, _ = smoother_weights(PRESPECIFIED.family, points, query)
    return float(np.clip(weights @ scores, *SCORE_RANGE))


def new_trial_answer(
    axes: FoldAxes, scores: np.ndarray, parameters: np.ndarray, level: float
) -> TrialInterval:
    """The pre-specified predictor's score of a trial's parameters (8,) on one target's
    reference ``scores`` (n,; NaN unrated), its CV+ interval and the constant's."""
    y = np.asarray(scores, dtype=float)
    rated = np.isfinite(y)
    x = np.asarray(parameters, dtype=float).reshape(1, -1)
    if len(y) != len(axes.groups) or not np.all(np.isfinite(x)):
        raise NewTrialError("one score per reference trial and finite parameters are needed")
    mu, residuals, means, spread, sizes = [], [], [], [], []
    for k, (transform, points) in enumerate(zip(axes.folds, axes.fold_points, strict=True)):
        held = np.flatnonzero(rated & (axes.groups == k))
        train = np.flatnonzero(rated & (axes.groups != k))
        if not len(held):
            continue
        if not len(train):
            raise NewTrialError("every fold needs rated trials outside it")
        query = _points(transform, x)[0]
        prediction = _nearest(points[train], y[train], query)
        mean = float(y[train].mean())
        for i in held:
            mu.append(prediction)
            residuals.append(abs(y[i] - _nearest(points[train], y[train], points[i])))
            means.append(mean)
            spread.append(abs(y[i] - mean))
        sizes.append(len(held))
    ends = [
        cv_plus(m, r, level, bounds=SCORE_RANGE, fold_sizes=sizes)
        for m, r in ((mu, residuals), (means, spread))
    ]
    return TrialInterval(
        score=_nearest(axes.full_points[rated], y[rated], _points(axes.full, x)[0]),
        low=ends[0].low,
        high=ends[0].high,
        constant=float(y[rated].mean()),
        constant_low=ends[1].low,
        constant_high=ends[1].high,
        guaranteed=ends[0].guaranteed,
    )
