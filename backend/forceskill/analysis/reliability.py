"""Inter-rater reliability of a rating campaign: ICC in the form the design allows,
Krippendorff's alpha (ordinal, missing ratings allowed), per-rater bias, and the model against
the raters' consensus.

Arrays: ``ratings`` is (n_items, n_raters) with NaN where a rater did not rate an item (the
campaign's balanced design leaves most cells empty when each trial has fewer raters than the
campaign). The ICC forms are :func:`forceskill.analysis.experts.intraclass_correlations`
(Shrout-Fleiss, tested against pingouin): ICC(2,1) and ICC(2,k) when every counted item was
rated by every rater (fully crossed), ICC(1,1) when raters differ by item (each item's ``k``
ratings taken as exchangeable). Their 95 % intervals are the exact F intervals; alpha's and
Spearman's are percentile bootstraps over items with a recorded seed (:data:`BOOTSTRAP`
resamples), since neither has a closed-form interval that holds on few items.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import stats

from forceskill.analysis.assessment import baseline_loo
from forceskill.analysis.experts import RatingsError, intraclass_correlations, spearman_or_none

BOOTSTRAP = 1000
"""Resamples of every bootstrap interval here."""
LEVEL = 0.95
MIN_ITEMS = 3
"""Fewest items with enough ratings for any coefficient to be reported."""


@dataclass(frozen=True)
class Estimate:
    """A coefficient with its 95 % interval (``None`` bounds when the interval is undefined)."""

    value: float
    low: float | None
    high: float | None
    n_items: int
    method: str


@dataclass(frozen=True)
class IccResult:
    """The ICC forms the design allows: ``design`` is ``crossed`` or ``one_way``."""

    design: str
    single: Estimate  # ICC(2,1) crossed, ICC(1,1) one-way
    average: Estimate | None  # ICC(2,k) when crossed
    k: int


@dataclass(frozen=True)
class RaterBias:
    """A rater's mean difference from the mean of the others on the items they shared."""

    rater: int
    bias: float
    low: float | None
    high: float | None
    n_items: int
    flagged: bool  # the interval lies wholly on one side of 0


@dataclass(frozen=True)
class ModelAgreement:
    """Held-out predictions against the consensus, beside the constant baseline."""

    n_items: int
    mae: float
    baseline_mae: float
    beats_baseline: bool
    spearman: Estimate | None


def _as_table(ratings: np.ndarray) -> np.ndarray:
    x = np.asarray(ratings, dtype=float)
    if x.ndim != 2:
        raise RatingsError("ratings must be an (n_items, n_raters) table")
    return x


def icc(ratings: np.ndarray, k: int) -> IccResult:
    """ICC of a campaign: crossed when every rater rated every counted item, else one-way.

    Parameters
    ----------
    ratings : ndarray, shape (n_items, n_raters), NaN where unrated
    k : int
        Ratings per item of the design. Crossed (``k`` equals the number of raters): the items
        every rater rated, ICC(2,1) and ICC(2,k). Otherwise the items with at least ``k``
        ratings, their first ``k`` (by rater column) as one row: ICC(1,1).
    """
    x = _as_table(ratings)
    n_raters = x.shape[1]
    if k == n_raters:
        table = x[np.all(np.isfinite(x), axis=1)]
        design = "crossed"
    else:
        rows = [row[np.isfinite(row)][:k] for row in x if np.isfinite(row).sum() >= k]
        table = np.array(rows).reshape(len(rows), k)
        design = "one_way"
    if len(table) < MIN_ITEMS or k < 2:
        raise RatingsError(
            f"an ICC needs at least {MIN_ITEMS} items with {k} ratings each and k >= 2, "
            f"there are {len(table)}"
        )
    forms = {f.form: f for f in intraclass_correlations(table, alpha=1 - LEVEL)}

    def estimate(form: str, name: str) -> Estimate:
        f = forms[form]
        return Estimate(f.icc, f.ci_low, f.ci_high, len(table), f"{name} (F interval)")

    if design == "crossed":
        return IccResult(design, estimate("ICC2", "ICC(2,1)"), estimate("ICC2k", "ICC(2,k)"), k)
    return IccResult(design, estimate("ICC1", "ICC(1,1)"), None, k)


def _coincidence(ratings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per item its value counts (n_items, n_values) and 1 / (m_u - 1) for pairable items."""
    x = _as_table(ratings)
    values = np.unique(x[np.isfinite(x)])
    if values.size == 0:
        raise RatingsError("there are no ratings yet")
    counts = np.stack([(x == v).sum(axis=1) for v in values], axis=1).astype(float)
    m = counts.sum(axis=1)
    weight = np.where(m >= 2, 1.0 / np.maximum(m - 1, 1), 0.0)
    return counts, weight


def _alpha_from(counts: np.ndarray, weight: np.ndarray, multiplicity: np.ndarray) -> float:
    """Ordinal alpha from value counts, each item counted ``multiplicity`` times."""
    w = weight * multiplicity
    observed = (counts * w[:, None]).T @ counts - np.diag((counts * w[:, None]).sum(axis=0))
    n_c = observed.sum(axis=1)
    n = n_c.sum()
    cumulative = np.cumsum(n_c)
    # delta^2(c, k) = (sum_{g=c..k} n_g - (n_c + n_k) / 2)^2 for c <= k (Krippendorff 2011)
    low = np.minimum.outer(np.arange(len(n_c)), np.arange(len(n_c)))
    high = np.maximum.outer(np.arange(len(n_c)), np.arange(len(n_c)))
    between = cumulative[high] - np.where(low > 0, cumulative[np.maximum(low - 1, 0)], 0.0)
    delta = (between - (n_c[:, None] + n_c[None, :]) / 2.0) ** 2
    expected = np.outer(n_c, n_c)
    disagreement = float(np.sum(expected * delta))
    if n <= 1 or disagreement == 0.0:
        return math.nan
    return 1.0 - (n - 1) * float(np.sum(observed * delta)) / disagreement


def krippendorff_alpha_ordinal(ratings: np.ndarray) -> float:
    """Krippendorff's alpha with the ordinal metric; NaN cells are missing ratings.

    Only items with at least two ratings are pairable; NaN when the pairable values do not
    vary (no disagreement is possible).
    """
    counts, weight = _coincidence(ratings)
    return _alpha_from(counts, weight, np.ones(len(counts)))


def bootstrap_interval(
    statistic: Callable[[np.ndarray], float], n_items: int, seed: int
) -> tuple[float | None, float | None]:
    """Percentile interval of ``statistic(multiplicities)`` over items resampled with
    replacement (:data:`BOOTSTRAP` times, ``numpy.random.default_rng(seed)``); resamples where
    the statistic is undefined are dropped, and no interval is given when half of them are."""
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, n_items, size=(BOOTSTRAP, n_items))
    values = np.array([statistic(np.bincount(d, minlength=n_items)) for d in draws])
    values = values[np.isfinite(values)]
    if len(values) < BOOTSTRAP / 2:
        return None, None
    tail = (1 - LEVEL) / 2 * 100
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def alpha_estimate(ratings: np.ndarray, seed: int) -> Estimate:
    """Ordinal alpha of the pairable items with its bootstrap interval over them."""
    counts, weight = _coincidence(ratings)
    pairable = weight > 0
    counts, weight = counts[pairable], weight[pairable]
    n = len(counts)
    if n < MIN_ITEMS:
        raise RatingsError(f"alpha needs at least {MIN_ITEMS} items rated twice, there are {n}")
    value = _alpha_from(counts, weight, np.ones(n))
    if not math.isfinite(value):
        raise RatingsError("the ratings do not vary: alpha is undefined")
    low, high = bootstrap_interval(lambda mult: _alpha_from(counts, weight, mult), n, seed)
    return Estimate(value, low, high, n, "Krippendorff's alpha, ordinal (bootstrap over items)")


def rater_bias(ratings: np.ndarray) -> list[RaterBias]:
    """Each rater's mean (score - mean of the other ratings of the item), with a t interval.

    Counted on the items the rater and at least one other rater rated; flagged when the 95 %
    interval excludes 0 (the rater scores higher or lower than the others, beyond chance).
    """
    x = _as_table(ratings)
    result = []
    for r in range(x.shape[1]):
        others = np.delete(x, r, axis=1)
        shared = np.isfinite(x[:, r]) & np.isfinite(others).any(axis=1)
        n = int(shared.sum())
        if n == 0:
            continue
        diff = x[shared, r] - np.nanmean(others[shared], axis=1)
        mean = float(diff.mean())
        if n < 2 or float(diff.std(ddof=1)) == 0.0:
            low = high = None if n < 2 else mean
        else:
            half = float(stats.t.ppf(0.5 + LEVEL / 2, n - 1) * diff.std(ddof=1) / math.sqrt(n))
            low, high = mean - half, mean + half
        flagged = low is not None and high is not None and (low > 0 or high < 0)
        result.append(RaterBias(r, mean, low, high, n, flagged))
    return result


def model_agreement(predictions: np.ndarray, consensus: np.ndarray, seed: int) -> ModelAgreement:
    """Held-out predictions (n,) against the consensus (n,): MAE beside the constant baseline
    (each item predicted by the mean of the others' consensus) and Spearman's rho with its
    bootstrap interval over items."""
    p, c = np.asarray(predictions, dtype=float), np.asarray(consensus, dtype=float)
    n = len(c)
    if n < MIN_ITEMS:
        raise RatingsError(f"the model is compared on at least {MIN_ITEMS} items, there are {n}")
    mae = float(np.mean(np.abs(p - c)))
    baseline = float(np.mean(np.abs(baseline_loo(c) - c)))
    rho = spearman_or_none(p, c)
    spearman = None
    if rho is not None:

        def resampled(mult: np.ndarray) -> float:
            index = np.repeat(np.arange(n), mult)
            value = spearman_or_none(p[index], c[index])
            return math.nan if value is None else value

        low, high = bootstrap_interval(resampled, n, seed)
        spearman = Estimate(rho, low, high, n, "Spearman's rho (bootstrap over items)")
    return ModelAgreement(n, mae, baseline, mae < baseline, spearman)
