"""What a held-out error may claim: permutation p-values, Holm's correction, CV+ intervals and
leave-subject-out folds.

- **Permutation p-value** of an error (lower is better): ``(1 + #{shuffled <= observed}) /
  (1 + shuffles)``, so it is never 0 and is valid for any number of shuffles (Phipson & Smyth
  2010).
- **Holm's step-down correction** of several p-values (Holm 1979): the family-wise error stays
  at most alpha whatever their dependence.
- **CV+ intervals** (Barber, Candès, Ramdas, Tibshirani 2021): for a new trial, every held-out
  trial ``i`` gives ``mu_-k(i)(x) -+ R_i``, the prediction of the model that did not see ``i``'s
  fold with ``i``'s held-out residual; the interval runs from the ``floor(alpha (n + 1))``-th
  smallest lower end to the ``ceil((1 - alpha)(n + 1))``-th smallest upper end. For any
  predictor and any distribution of exchangeable trials its coverage is at least
  ``1 - 2 alpha`` with one trial per fold (jackknife+) and at least ``1 - 2 alpha -
  min(2 (1 - 1/K) / (n/K + 1), (1 - K/n) / (K + 1))`` with K equal folds (their Theorem 4).
- **Leave-subject-out folds**: every trial of one subject out together, so a student who cut
  twice is never both trained on and judged.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


class InferenceError(ValueError):
    """Inputs a procedure cannot use, with the reason."""


def permutation_p(observed: float, shuffled: ArrayLike) -> float:
    """P-value of an observed error against errors of the same procedure on shuffled scores."""
    values = np.asarray(shuffled, dtype=float).ravel()
    if values.size == 0 or not np.all(np.isfinite(values)) or not math.isfinite(observed):
        raise InferenceError("the errors must be finite numbers, at least one shuffled")
    return float((1 + np.count_nonzero(values <= observed)) / (1 + values.size))


def holm(p_values: ArrayLike) -> np.ndarray:
    """Holm-adjusted p-values in the input order (monotone, at most 1)."""
    p = np.asarray(p_values, dtype=float).ravel()
    if p.size == 0 or not np.all((p >= 0) & (p <= 1)):
        raise InferenceError("p-values must be numbers in [0, 1], at least one")
    order = np.argsort(p, kind="stable")
    scaled = (p.size - np.arange(p.size)) * p[order]
    adjusted = np.empty_like(p)
    adjusted[order] = np.minimum(np.maximum.accumulate(scaled), 1.0)
    return adjusted


@dataclass(frozen=True)
class PlusInterval:
    """A CV+ (or jackknife+) interval at a nominal level, and the coverage it guarantees
    (None where the folds are unequal: the theorem assumes equal folds)."""

    low: float
    high: float
    level: float
    guaranteed: float | None


def _guarantee(alpha: float, fold_sizes: Sequence[int]) -> float | None:
    """Barber et al.'s lower bound on coverage: jackknife+ and CV+ with equal folds."""
    n, k = sum(fold_sizes), len(fold_sizes)
    if len(set(fold_sizes)) != 1:
        return None
    if k == n:
        return max(0.0, 1.0 - 2.0 * alpha)
    slack = min(2.0 * (1.0 - 1.0 / k) / (n / k + 1.0), (1.0 - k / n) / (k + 1.0))
    return max(0.0, 1.0 - 2.0 * alpha - slack)


def cv_plus(
    predictions: ArrayLike,
    residuals: ArrayLike,
    level: float,
    *,
    bounds: tuple[float, float],
    fold_sizes: Sequence[int] | None = None,
) -> PlusInterval:
    """The CV+ interval of one new trial, clipped to the score scale ``bounds``.

    Parameters
    ----------
    predictions : array_like, shape (n,)
        For each held-out trial ``i``, the new trial's prediction by the model fitted without
        ``i``'s fold.
    residuals : array_like, shape (n,)
        ``|y_i - mu_-k(i)(x_i)|``, each held-out trial's absolute error.
    level : float
        Nominal coverage, e.g. 0.8.
    bounds : (float, float)
        The score scale; an end the order statistics cannot bound (too few trials for the
        level) is the scale's end.
    fold_sizes : sequence of int, optional
        Trials per fold (summing to n); ``None`` is one trial per fold, the jackknife+.
    """
    mu = np.asarray(predictions, dtype=float).ravel()
    r = np.abs(np.asarray(residuals, dtype=float).ravel())
    if mu.size != r.size or mu.size < 2:
        raise InferenceError("predictions and residuals must pair up, at least 2 of each")
    if not (np.all(np.isfinite(mu)) and np.all(np.isfinite(r))):
        raise InferenceError("predictions and residuals must be finite")
    if not (math.isfinite(level) and 0.0 < level < 1.0):
        raise InferenceError(f"the level must be between 0 and 1, got {level!r}")
    sizes = list(fold_sizes) if fold_sizes is not None else [1] * mu.size
    if sum(sizes) != mu.size or min(sizes) < 1:
        raise InferenceError("the fold sizes must be positive and add up to the trials")
    n, alpha = mu.size, 1.0 - level
    k_low, k_high = math.floor(alpha * (n + 1)), math.ceil(level * (n + 1))
    lows, highs = np.sort(mu - r), np.sort(mu + r)
    low = float(lows[k_low - 1]) if k_low >= 1 else bounds[0]
    high = float(highs[k_high - 1]) if k_high <= n else bounds[1]
    return PlusInterval(
        min(max(low, bounds[0]), bounds[1]),
        min(max(high, bounds[0]), bounds[1]),
        level,
        _guarantee(alpha, sizes),
    )


def subject_folds(subjects: Sequence[Hashable]) -> list[np.ndarray]:
    """Indices of each subject's trials, one fold per subject, in order of first appearance."""
    if len(subjects) < 2:
        raise InferenceError("leave-subject-out needs at least two trials")
    order: dict[Hashable, list[int]] = {}
    for i, subject in enumerate(subjects):
        order.setdefault(subject, []).append(i)
    if len(order) < 2:
        raise InferenceError("leave-subject-out needs at least two subjects")
    return [np.array(indices) for indices in order.values()]
