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


@dataclass(frozen=True, eq=False)
class HeldOut:
    """One target's folds as the evidence judged them: per fold with rated trials, its rated
    training trials, the held-out errors of its rated trials and its training mean."""

    folds: tuple[int, ...]
    train: tuple[np.ndarray, ...]
    residuals: tuple[np.ndarray, ...]
    means: tuple[float, ...]
    spread: tuple[np.ndarray, ...]  # the constant's held-out errors


def held_out(axes: FoldAxes, scores: np.ndarray) -> HeldOut:
    """The held-out errors of one target's reference ``scores`` (n,; NaN unrated): they do not
    depend on the new trial, so a page answering many trials computes them once."""
    y = np.asarray(scores, dtype=float)
    if len(y) != len(axes.groups):
        raise NewTrialError("one score per reference trial is needed")
    rated = np.isfinite(y)
    folds, train, residuals, means, spread = [], [], [], [], []
    for k, points in enumerate(axes.fold_points):
        held = np.flatnonzero(rated & (axes.groups == k))
        inside = np.flatnonzero(rated & (axes.groups != k))
        if not len(held):
            continue
        if not len(inside):
            raise NewTrialError("every fold needs rated trials outside it")
        mean = float(y[inside].mean())
        folds.append(k)
        train.append(inside)
        residuals.append(
            np.array([abs(y[i] - _nearest(points[inside], y[inside], points[i])) for i in held])
        )
        means.append(mean)
        spread.append(np.abs(y[held] - mean))
    return HeldOut(tuple(folds), tuple(train), tuple(residuals), tuple(means), tuple(spread))


def trial_points(axes: FoldAxes, parameters: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A trial's parameters (8,) on the reference's axes (d,) and on each fold's (folds, d)."""
    x = np.asarray(parameters, dtype=float).reshape(1, -1)
    if x.shape[1] != len(PARAMETER_NAMES) or not np.all(np.isfinite(x)):
        raise NewTrialError(f"the trial's {len(PARAMETER_NAMES)} parameters must be finite")
    return _points(axes.full, x)[0], np.vstack([_points(t, x) for t in axes.folds])


def new_trial_answer(
    axes: FoldAxes,
    scores: np.ndarray,
    parameters: np.ndarray,
    level: float,
    errors: HeldOut | None = None,
    points: tuple[np.ndarray, np.ndarray] | None = None,
) -> TrialInterval:
    """The pre-specified predictor's score of a trial's parameters (8,) on one target's
    reference ``scores`` (n,; NaN unrated), its CV+ interval and the constant's. ``errors``
    (:func:`held_out` of the same scores) and ``points`` (:func:`trial_points` of the same
    trial) are reused when a page answers many targets and trials."""
    y = np.asarray(scores, dtype=float)
    full, on_folds = points if points is not None else trial_points(axes, parameters)
    found = errors if errors is not None else held_out(axes, y)
    rated = np.isfinite(y)
    mu, means = [], []
    for k, inside, residuals, mean in zip(
        found.folds, found.train, found.residuals, found.means, strict=True
    ):
        query = on_folds[k]
        mu.append(np.full(len(residuals), _nearest(axes.fold_points[k][inside], y[inside], query)))
        means.append(np.full(len(residuals), mean))
    sizes = [len(r) for r in found.residuals]
    ends = [
        cv_plus(np.concatenate(m), np.concatenate(r), level, bounds=SCORE_RANGE, fold_sizes=sizes)
        for m, r in ((mu, found.residuals), (means, found.spread))
    ]
    return TrialInterval(
        score=_nearest(axes.full_points[rated], y[rated], full),
        low=ends[0].low,
        high=ends[0].high,
        constant=float(y[rated].mean()),
        constant_low=ends[1].low,
        constant_high=ends[1].high,
        guaranteed=ends[0].guaranteed,
    )
