"""Descriptive ("traditional") force metrics and their group tests (thesis 5.5).

Per trial: mean force, force SD, peak force, scaled force (mean / peak, an overshoot index),
mean absolute time derivative (aggressiveness) and force integral (cutting energy). Group tests
by expert score: Levene for unequal variances, Welch's ANOVA and Games-Howell post-hoc (scipy's
``f_oneway``, and ``tukey_hsd``'s ``equal_var=False`` formulas for the pairs only), and Spearman
correlations judged against the critical value for the sample size.

Profiles have shape ``(n_incisions, n_samples)``; forces are in newtons when the trial is
calibrated, otherwise in the reference cohort's normalised units.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from functools import cache
from typing import Any

import numpy as np
from scipy import stats

METRIC_NAMES = (
    "mean_force",
    "force_sd",
    "peak_force",
    "scaled_force",
    "mean_abs_derivative",
    "force_integral",
)
_EXACT_SPEARMAN_MAX_N = 9  # n! permutations enumerated exactly up to this n
_SPEARMAN_DRAWS = 200_000
_PERMUTED_SPEARMAN_MAX_N = 100  # above: the t approximation (permutations grow as n x draws)


class InsufficientGroupsError(ValueError):
    """Raised when a group test gets fewer than two groups of at least two values."""


@dataclass(frozen=True)
class ForceMetrics:
    """The six descriptive metrics of one trial (units of force, force*s, force/s)."""

    mean_force: float
    force_sd: float
    peak_force: float
    scaled_force: float
    mean_abs_derivative: float
    force_integral: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def force_metrics(profiles: np.ndarray, dt: float) -> ForceMetrics:
    """Descriptive metrics over all incisions of a trial.

    Parameters
    ----------
    profiles : ndarray, shape (n_incisions, n_samples)
    dt : float
        Sampling step (s).

    Returns
    -------
    ForceMetrics
        Mean, SD and peak over all samples; scaled force = mean / peak (0 when the peak is not
        positive); mean ``|df/dt|`` by forward differences; force integral = mean over
        incisions of ``sum f dt``.
    """
    f = np.asarray(profiles, dtype=float)
    if f.ndim != 2 or f.shape[1] < 2 or not np.all(np.isfinite(f)):
        raise ValueError("profiles must be a finite (n_incisions, n_samples >= 2) array")
    peak = float(f.max())
    mean = float(f.mean())
    return ForceMetrics(
        mean_force=mean,
        force_sd=float(f.std()),
        peak_force=peak,
        scaled_force=mean / peak if peak > 0 else 0.0,
        mean_abs_derivative=float(np.mean(np.abs(np.diff(f, axis=1))) / dt),
        force_integral=float(np.mean(f.sum(axis=1) * dt)),
    )


@dataclass(frozen=True)
class PairwiseComparison:
    """Games-Howell comparison of two score groups."""

    group_a: Any
    group_b: Any
    mean_difference: float
    p_value: float
    significant: bool


@dataclass(frozen=True)
class GroupTests:
    """Levene, Welch's ANOVA and Games-Howell results for one metric grouped by score."""

    groups: tuple[Any, ...]
    group_means: tuple[float, ...]
    levene_statistic: float
    levene_p: float
    welch_statistic: float
    welch_p: float
    pairwise: tuple[PairwiseComparison, ...]
    alpha: float

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["groups"] = list(self.groups)
        data["group_means"] = list(self.group_means)
        data["pairwise"] = [asdict(p) for p in self.pairwise]
        return data


def group_tests(
    values: Sequence[float] | np.ndarray, groups: Sequence[Any], alpha: float = 0.05
) -> GroupTests:
    """Compare a quantity across score groups without assuming equal variances.

    Parameters
    ----------
    values : array-like, shape (n,)
        One value per observation (e.g. per force sample, as in Fig. 5.8).
    groups : sequence or numeric ndarray, length n
        The group (expert score) of each observation.
    alpha : float
        Family-wise error rate of the post-hoc comparisons.

    Returns
    -------
    GroupTests
    """
    x = np.asarray(values, dtype=float)
    if isinstance(groups, np.ndarray) and groups.dtype.kind in "fiu":  # numbers: sorted at once
        if x.shape != groups.shape:
            raise ValueError("values and groups must have the same length")
        unique, codes = np.unique(groups, return_inverse=True)
        keys = unique.tolist()
    else:
        labels = list(groups)
        if x.shape != (len(labels),):
            raise ValueError("values and groups must have the same length")
        keys = sorted(set(labels))
        position = {key: i for i, key in enumerate(keys)}
        codes = np.fromiter((position[lab] for lab in labels), dtype=int, count=len(labels))
    samples = [x[codes == i] for i in range(len(keys))]
    usable = [(k, s) for k, s in zip(keys, samples, strict=True) if s.size >= 2]
    if len(usable) < 2:
        raise InsufficientGroupsError(
            "group tests need at least two groups with two or more values each"
        )
    keys = [k for k, _ in usable]
    samples = [s for _, s in usable]
    levene = stats.levene(*samples)
    welch = stats.f_oneway(*samples, equal_var=False)
    pairs = list(itertools.combinations(range(len(keys)), 2))
    games_howell = games_howell_p(samples, pairs)
    pairwise = tuple(
        PairwiseComparison(
            group_a=keys[i],
            group_b=keys[j],
            mean_difference=float(samples[i].mean() - samples[j].mean()),
            p_value=float(p),
            significant=bool(p < alpha),
        )
        for (i, j), p in zip(pairs, games_howell, strict=True)
    )
    return GroupTests(
        groups=tuple(keys),
        group_means=tuple(float(s.mean()) for s in samples),
        levene_statistic=float(levene.statistic),
        levene_p=float(levene.pvalue),
        welch_statistic=float(welch.statistic),
        welch_p=float(welch.pvalue),
        pairwise=pairwise,
        alpha=alpha,
    )


def games_howell_p(samples: list[np.ndarray], pairs: list[tuple[int, int]]) -> np.ndarray:
    """Games-Howell p-values of the given pairs of groups, shape (len(pairs),).

    The formulas of ``scipy.stats.tukey_hsd(..., equal_var=False)`` (Welch's standard error
    and degrees of freedom, the studentized range over all groups), evaluated for the pairs
    asked only: scipy integrates the whole k x k matrix, diagonal and mirror included, each
    entry tens of milliseconds, so a cohort view spent more than twice what it needs.
    """
    means = np.array([s.mean() for s in samples])
    var_n = np.array([s.var(ddof=1) / s.size for s in samples])
    dof = np.array([s.size - 1 for s in samples])
    i, j = (np.array(side, dtype=int) for side in zip(*pairs, strict=True))
    standard_error = np.sqrt(var_n[i] + var_n[j]) / 2**0.5
    welch_df = (var_n[i] + var_n[j]) ** 2 / (var_n[i] ** 2 / dof[i] + var_n[j] ** 2 / dof[j])
    t_stat = np.abs(means[i] - means[j]) / standard_error
    return stats.studentized_range.sf(t_stat, len(samples), welch_df)


@cache  # deterministic in (n, alpha, tails) and ~0.1 s above n = 9: computed once
def spearman_critical_value(n: int, alpha: float = 0.05, tails: int = 1) -> float:
    """Critical |rho| of Spearman's rank correlation under the null of no association.

    Exact (all permutations) for ``n <= 9``; up to ``n = 100`` the quantile of 200,000 seeded
    random permutations (reproducible, within about 0.005 of the tables); above, the
    t approximation ``t / sqrt(n - 2 + t^2)`` with t on n - 2 degrees of freedom (cohorts of
    thousands). The thesis uses the one-tailed 5 % value 0.446 for n = 15 (ref. [172]).

    Parameters
    ----------
    n : int
        Number of paired observations (>= 4).
    alpha : float
        Significance level.
    tails : {1, 2}

    Returns
    -------
    float
        Smallest rho with ``P(rho_null >= rho) <= alpha / (tails == 2 ? 2 : 1)``.
    """
    if n < 4:
        raise ValueError(f"Spearman critical values need n >= 4, got {n}")
    if tails not in (1, 2):
        raise ValueError("tails must be 1 or 2")
    level = alpha / tails
    if n > _PERMUTED_SPEARMAN_MAX_N:  # 200,000 permutations of n ranks would not fit in memory
        t = float(stats.t.ppf(1.0 - level, n - 2))
        return t / math.sqrt(n - 2 + t * t)
    ranks = np.arange(n, dtype=float)
    if n <= _EXACT_SPEARMAN_MAX_N:
        perms = np.array(list(itertools.permutations(range(n))), dtype=float)
    else:
        rng = np.random.default_rng(n)
        perms = rng.permuted(np.tile(ranks, (_SPEARMAN_DRAWS, 1)), axis=1)
    d2 = ((perms - ranks) ** 2).sum(axis=1)
    values, counts = np.unique(np.round(1.0 - 6.0 * d2 / (n * (n * n - 1)), 12), return_counts=True)
    upper_tail = np.cumsum(counts[::-1])[::-1] / d2.size  # P(rho_null >= values[i])
    candidates = values[upper_tail <= level + 1e-12]
    return float(candidates[0]) if candidates.size else 1.0


@dataclass(frozen=True)
class Correlation:
    """Spearman correlation of one quantity with one expert's scores."""

    name: str
    rho: float | None
    p_value: float | None
    n: int
    critical_value: float
    significant: bool


def spearman_table(
    quantities: Mapping[str, Sequence[float]], scores: Sequence[float], alpha: float = 0.05
) -> list[Correlation]:
    """Spearman rho of each named quantity with the scores, judged by the critical value.

    Parameters
    ----------
    quantities : mapping name -> values, each of length n
    scores : sequence of length n
    alpha : float
        One-tailed significance level of the critical value (as in the thesis).

    Returns
    -------
    list of Correlation
        ``rho`` and ``p_value`` are None where a quantity or the scores are constant.
    """
    y = np.asarray(scores, dtype=float)
    critical = spearman_critical_value(len(y), alpha)
    table = []
    for name, values in quantities.items():
        x = np.asarray(values, dtype=float)
        if x.shape != y.shape:
            raise ValueError(f"{name}: {x.size} values for {y.size} scores")
        result = stats.spearmanr(x, y)
        rho, p = float(result.statistic), float(result.pvalue)
        defined = math.isfinite(rho)
        table.append(
            Correlation(
                name=name,
                rho=rho if defined else None,
                p_value=p if defined else None,
                n=int(y.size),
                critical_value=critical,
                significant=bool(defined and abs(rho) >= critical),
            )
        )
    return table
