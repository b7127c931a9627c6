"""A proficiency standard with a method: contrasting groups, or a tolerance interval of the
experts' trials.

- **Contrasting groups** (Livingston & Zieky 1982): normal distributions fitted to novices' and
  experts' values of one quantity; the cut is where their densities cross between the two means.
  Its interval is the 2.5-97.5 % percentile interval of the cut over seeded bootstrap
  resamples of both groups (its real coverage: :data:`MIN_GROUP`).
- **Tolerance interval** (Howe 1969): the range that holds ``coverage`` of the experts'
  population with confidence ``confidence``, ``mean +- k sd`` with Howe's ``k``.

Either needs at least :data:`MIN_GROUP` trials in each group it uses; with fewer the standard
cannot be set, and :class:`StandardError` says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

MIN_GROUP = 15
"""Fewest trials per group. The contrasting-groups interval is a nominal 95 % percentile
bootstrap; in seeded simulations of three pairs of normal groups (1,000 runs each) it held the
true crossing in 87-93 % of runs with 8-10 trials per group and 91-95 % from 15 on
(``tests/analysis/test_standard.py`` checks at least 90 % at 20)."""

Side = Literal["above", "below"]


class StandardError(ValueError):
    """A standard that cannot be set from these values, with the reason."""


@dataclass(frozen=True)
class ContrastingGroups:
    """The cut between novices and experts, its bootstrap interval, and the experts' side."""

    cut: float
    low: float
    high: float
    expert_side: Side
    n_novice: int
    n_expert: int
    resamples: int


@dataclass(frozen=True)
class ToleranceInterval:
    """``low``-``high`` holds ``coverage`` of the experts' values with ``confidence``."""

    low: float
    high: float
    coverage: float
    confidence: float
    n_expert: int


def _values(values: ArrayLike, group: str) -> NDArray[np.float64]:
    x = np.asarray(values, dtype=float).ravel()
    if not np.all(np.isfinite(x)):
        raise StandardError(f"the {group} values must be finite numbers")
    if x.size < MIN_GROUP:
        raise StandardError(
            f"the standard cannot be set yet: it needs at least {MIN_GROUP} {group} trials, "
            f"there are {x.size}"
        )
    if np.ptp(x) == 0:
        raise StandardError(f"the {group} values are all equal: their spread is unknown")
    return x


def density_crossing(
    m_novice: ArrayLike, s_novice: ArrayLike, m_expert: ArrayLike, s_expert: ArrayLike
) -> NDArray[np.float64]:
    """Where two normal densities cross, the root nearer the means' midpoint (elementwise).

    The log densities are equal where ``a x**2 + b x + c = 0``; with equal SDs the one root is
    the midpoint, with no real root (one density above the other everywhere) the midpoint too.
    """
    m1, s1, m2, s2 = (np.asarray(v, dtype=float) for v in (m_novice, s_novice, m_expert, s_expert))
    a = 1.0 / (2 * s2**2) - 1.0 / (2 * s1**2)
    b = m1 / s1**2 - m2 / s2**2
    c = m2**2 / (2 * s2**2) - m1**2 / (2 * s1**2) + np.log(s2 / s1)
    middle = 0.5 * (m1 + m2)
    quadratic = np.abs(a) > 1e-12 * np.abs(b)
    disc = np.where(quadratic, b**2 - 4 * a * c, 0.0)
    safe_a = np.where(quadratic, a, 1.0)
    roots = -b[..., None] + np.array([-1.0, 1.0]) * np.sqrt(np.maximum(disc, 0.0))[..., None]
    roots = roots / (2 * safe_a[..., None])
    nearer = np.take_along_axis(
        roots, np.argmin(np.abs(roots - middle[..., None]), axis=-1)[..., None], axis=-1
    )[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        linear = np.where(b != 0, -c / np.where(b != 0, b, 1.0), middle)
    return np.where(quadratic, np.where(disc >= 0, nearer, middle), linear)


def contrasting_groups(
    novice: ArrayLike, expert: ArrayLike, *, resamples: int = 2000, seed: int = 0
) -> ContrastingGroups:
    """The contrasting-groups cut with its seeded bootstrap percentile interval (nominal 95 %)."""
    x_novice, x_expert = _values(novice, "novice"), _values(expert, "expert")
    if not 200 <= resamples <= 100_000:
        raise StandardError("resamples must be 200 to 100,000")
    groups = (x_novice, x_expert)
    cut = float(density_crossing(*(f(x) for x in groups for f in (np.mean, _sd))))
    rng = np.random.default_rng(seed)
    again = [rng.choice(x, (resamples, x.size)) for x in groups]
    sds = [_sd(x, axis=1) for x in again]
    spread = (sds[0] > 0) & (sds[1] > 0)  # a resample of one repeated value has no spread
    cuts = density_crossing(
        again[0].mean(axis=1)[spread],
        sds[0][spread],
        again[1].mean(axis=1)[spread],
        sds[1][spread],
    )
    low, high = (float(v) for v in np.percentile(cuts, [2.5, 97.5]))
    side: Side = "above" if x_expert.mean() > x_novice.mean() else "below"
    return ContrastingGroups(cut, low, high, side, x_novice.size, x_expert.size, int(cuts.size))


def _sd(x: NDArray, axis: int | None = None) -> NDArray:
    return np.std(x, ddof=1, axis=axis)


def tolerance_interval(
    expert: ArrayLike, *, coverage: float = 0.9, confidence: float = 0.95
) -> ToleranceInterval:
    """Howe's two-sided normal tolerance interval of the experts' values."""
    x = _values(expert, "expert")
    for name, value in (("coverage", coverage), ("confidence", confidence)):
        if not (math.isfinite(value) and 0.5 <= value < 1.0):
            raise StandardError(f"{name} must be at least 0.5 and below 1, got {value!r}")
    n = x.size
    z = stats.norm.ppf(0.5 + coverage / 2)
    k = math.sqrt((n - 1) * (1 + 1 / n) * z**2 / stats.chi2.ppf(1 - confidence, n - 1))
    mean, sd = float(x.mean()), float(x.std(ddof=1))
    return ToleranceInterval(mean - k * sd, mean + k * sd, coverage, confidence, n)
