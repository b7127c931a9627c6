"""The human yardstick: how far each expert is from the others, so a model's error is read
against the raters' own.

For each expert, on the trials every rater scored: the mean absolute error of their score
against the mean of the other experts' scores, and Cohen's quadratic-weighted kappa against that
mean, ``1 - sum (x_i - y_i)**2 / (sum_ij (x_i - y_j)**2 / n)``. On whole-point scores that is
exactly the categorical quadratic-weighted kappa (the weights' scale cancels); here it also
takes the others' mean, which is not a whole point.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

MIN_SHARED = 3
"""Fewest trials every expert scored for the yardstick to be computed."""


class YardstickError(ValueError):
    """Scores a yardstick cannot be computed from, with the reason."""


@dataclass(frozen=True)
class RaterAgreement:
    """One expert against the mean of the others, on ``n`` trials all of them scored."""

    expert: str
    mae: float
    kappa: float | None  # None when the scores do not vary (kappa is undefined)
    n: int


def quadratic_kappa(x: ArrayLike, y: ArrayLike) -> float | None:
    """Cohen's quadratic-weighted kappa of paired scores; None if no disagreement is possible."""
    a, b = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    expected = float(np.mean((a[:, None] - b[None, :]) ** 2))
    if expected == 0.0:
        return None
    return 1.0 - float(np.mean((a - b) ** 2)) / expected


def rater_yardstick(scores: Mapping[str, ArrayLike]) -> list[RaterAgreement]:
    """Each expert against the others' mean, on the trials every expert scored (NaN = unscored)."""
    if len(scores) < 2:
        raise YardstickError("the yardstick needs at least two experts")
    table = np.vstack([np.asarray(v, dtype=float).ravel() for v in scores.values()])
    shared = np.all(np.isfinite(table), axis=0)
    if shared.sum() < MIN_SHARED:
        raise YardstickError(
            f"the yardstick needs at least {MIN_SHARED} trials every expert scored, "
            f"there are {int(shared.sum())}"
        )
    table = table[:, shared]
    result = []
    for row, expert in enumerate(scores):
        others = np.delete(table, row, axis=0).mean(axis=0)
        result.append(
            RaterAgreement(
                expert=expert,
                mae=float(np.mean(np.abs(table[row] - others))),
                kappa=quadratic_kappa(table[row], others),
                n=int(shared.sum()),
            )
        )
    return result
