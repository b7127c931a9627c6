"""The model's learning curve: its strict leave-one-out error against the number of rated
trials it learns from, so a school can see whether more ratings would help.

At each size ``n`` (10, 20, 40, ... below the number of rated trials, then all of them) the
rated trials are subsampled ``repeats`` times without replacement (seeded), the trials without
a score kept in every subsample (they shape the feature axes, as in a build), and the whole of
:func:`~forceskill.analysis.assessment.nested_loo` is run on each: the consensus target's
nested leave-one-out MAE beside the constant baseline's, summarised by their mean, standard
deviation and range over the subsamples. All trials form one subsample, so its spread is 0.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from forceskill.analysis.assessment import CONSENSUS, MIN_RATED, nested_loo

FIRST_SIZE = 10
DEFAULT_REPEATS = 20


@dataclass(frozen=True)
class CurvePoint:
    """The consensus target's nested-LOO MAE over ``repeats`` subsamples of ``n`` rated trials."""

    n: int
    repeats: int
    mae_mean: float
    mae_sd: float
    mae_min: float
    mae_max: float
    baseline_mae_mean: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def curve_sizes(n_rated: int) -> list[int]:
    """10, 20, 40, ... while below ``n_rated``, then ``n_rated`` (only it below 10)."""
    sizes, n = [], FIRST_SIZE
    while n < n_rated:
        sizes.append(n)
        n *= 2
    return [*sizes, n_rated]


def learning_curve(
    parameters: np.ndarray,
    consensus: np.ndarray,
    *,
    repeats: int = DEFAULT_REPEATS,
    seed: int = 0,
) -> list[CurvePoint]:
    """The consensus predictor's strict LOO MAE against the number of rated trials.

    Parameters
    ----------
    parameters : ndarray, shape (n, 8)
        Every trial of the reference, rated or not.
    consensus : ndarray, shape (n,)
        The consensus score per trial, NaN where unrated.
    repeats : int
        Subsamples per size below all the rated trials.
    seed : int
        Seed of ``numpy.random.default_rng``, drawing the subsamples.
    """
    p, y = np.asarray(parameters, dtype=float), np.asarray(consensus, dtype=float)
    rated = np.flatnonzero(np.isfinite(y))
    unrated = np.flatnonzero(~np.isfinite(y))
    if len(rated) <= MIN_RATED:
        raise ValueError(f"a learning curve needs more than {MIN_RATED} rated trials")
    rng = np.random.default_rng(seed)
    points = []
    for n in curve_sizes(len(rated)):
        draws = 1 if n == len(rated) else repeats
        errors, baselines = [], []
        for _ in range(draws):
            chosen = np.sort(np.concatenate([rng.choice(rated, n, replace=False), unrated]))
            record = nested_loo(p[chosen], {CONSENSUS: y[chosen]}).records[CONSENSUS]
            errors.append(record.loo_mae)
            baselines.append(record.baseline_mae)
        e = np.array(errors)
        points.append(
            CurvePoint(
                n=n,
                repeats=draws,
                mae_mean=float(e.mean()),
                mae_sd=float(e.std(ddof=1)) if draws > 1 else 0.0,
                mae_min=float(e.min()),
                mae_max=float(e.max()),
                baseline_mae_mean=float(np.mean(baselines)),
            )
        )
    return points
