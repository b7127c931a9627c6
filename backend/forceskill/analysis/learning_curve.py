"""A learning curve with an asymptote fitted to one trainee's (or a cohort's) trial outcomes.

Two families, each three parameters, trial number ``t = 1, 2, ...``:

- exponential: ``y = plateau - gain * exp(-rate * (t - 1))``;
- inverse power: ``y = plateau - gain * t ** (-rate)``.

The plateau is the level practice tends to; trials-to-plateau is the trial by which the curve
has covered :data:`SHARE` of the way from its start to the plateau (``1 + ln(20) / rate`` and
``20 ** (1 / rate)``). The family is the caller's choice, made before the data are seen
(exponential by default): picking the better-fitting one per trainee made the intervals cover
the truth less often (82 % instead of 95 % at 20 trials in seeded simulations). The curve is
fitted by least squares (scipy); the 95 % intervals are Student-t intervals from the fit's
covariance (n - 3 degrees of freedom): the plateau's directly, trials-to-plateau's from the
rate's interval on the log scale. In seeded simulations of noisy exponential learners they
covered the true values in about 95 % of runs at 8 and 20 trials (a residual bootstrap: 68-88 %);
``tests/analysis/test_learning_curve.py`` checks at least 90 %.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats
from scipy.optimize import OptimizeWarning, curve_fit

Family = Literal["exponential", "inverse power"]

SHARE = 0.95
"""Share of the improvement by which the plateau counts as reached."""

MIN_TRIALS = 5
"""Fewest trials a curve is fitted to (three parameters and two degrees of freedom left)."""

MIN_RATE, MAX_RATE = 1e-3, 50.0
"""Learning rates fitted: from a curve that crawls to one that jumps to its plateau at once."""


NEVER = 1e6
"""Trials-to-plateau reported for a curve too slow to reach its plateau in any practice."""


class CurveError(ValueError):
    """Outcomes a curve cannot be fitted to, with the reason."""


@dataclass(frozen=True)
class Interval:
    """A 95 % interval."""

    low: float
    high: float


@dataclass(frozen=True)
class LearningCurve:
    """The fitted curve with its plateau and trials-to-plateau and their 95 % intervals;
    ``fitted`` is the curve at each trial."""

    family: Family
    plateau: float
    gain: float
    rate: float
    trials_to_plateau: float
    plateau_interval: Interval
    trials_to_plateau_interval: Interval
    fitted: NDArray[np.float64]


def _exponential(t: NDArray[np.float64], plateau: float, gain: float, rate: float) -> NDArray:
    return plateau - gain * np.exp(-rate * (t - 1.0))


def _inverse_power(t: NDArray[np.float64], plateau: float, gain: float, rate: float) -> NDArray:
    return plateau - gain * t ** (-rate)


_CURVES: dict[Family, Callable[..., NDArray]] = {
    "exponential": _exponential,
    "inverse power": _inverse_power,
}


def _to_plateau(family: Family, rate: float) -> float:
    """Trials to cover SHARE of the improvement, at most :data:`NEVER` (a curve that crawls)."""
    left = math.log(1.0 / (1.0 - SHARE))
    if family == "exponential":
        return min(1.0 + left / rate, NEVER)
    return math.exp(min(left / rate, math.log(NEVER)))


def _fit(family: Family, t: NDArray, y: NDArray) -> tuple[NDArray, NDArray] | None:
    """(plateau, gain, rate) by least squares and their covariance, or None when it fails."""
    span = float(np.ptp(y)) or 1.0
    start = (float(y[-1]), float(y[-1] - y[0]) or span, 0.5)
    bounds = ([-np.inf, -np.inf, MIN_RATE], [np.inf, np.inf, MAX_RATE])
    with warnings.catch_warnings():
        warnings.simplefilter("error", OptimizeWarning)
        try:
            params, cov = curve_fit(_CURVES[family], t, y, p0=start, bounds=bounds, maxfev=5000)
        except (RuntimeError, OptimizeWarning, ValueError):
            return None
    if not (np.all(np.isfinite(params)) and np.all(np.isfinite(np.diag(cov)))):
        return None
    return params, cov


def fit_learning_curve(outcomes: ArrayLike, family: Family = "exponential") -> LearningCurve:
    """Fit a curve of ``family`` to outcomes in trial order, with its intervals.

    Raises
    ------
    CurveError
        Fewer than :data:`MIN_TRIALS` outcomes, non-finite ones, or a fit that fails.
    """
    y = np.asarray(outcomes, dtype=float).ravel()
    if y.size < MIN_TRIALS:
        raise CurveError(f"a learning curve needs at least {MIN_TRIALS} trials, got {y.size}")
    if not np.all(np.isfinite(y)):
        raise CurveError("the outcomes must be finite numbers")
    t = np.arange(1.0, y.size + 1.0)
    if family not in _CURVES:
        raise CurveError(f"the family must be one of {', '.join(_CURVES)}, got {family!r}")
    fit = _fit(family, t, y)
    if fit is None:
        raise CurveError(f"an {family} curve does not fit these outcomes (the fit did not settle)")
    params, cov = fit
    plateau, gain, rate = (float(v) for v in params)
    se_plateau, se_rate = math.sqrt(cov[0, 0]), math.sqrt(cov[2, 2])
    quantile = float(stats.t.ppf(0.975, y.size - 3))
    # the rate's interval on the log scale, no wider than the rates fitted at all
    log_rate_half = min(quantile * se_rate / rate, math.log(MAX_RATE / MIN_RATE))
    slow, fast = rate * math.exp(-log_rate_half), rate * math.exp(log_rate_half)
    return LearningCurve(
        family=family,
        plateau=plateau,
        gain=gain,
        rate=rate,
        trials_to_plateau=_to_plateau(family, rate),
        plateau_interval=Interval(plateau - quantile * se_plateau, plateau + quantile * se_plateau),
        trials_to_plateau_interval=Interval(
            _to_plateau(family, min(fast, MAX_RATE)), _to_plateau(family, max(slow, MIN_RATE))
        ),
        fitted=_CURVES[family](t, *params),
    )
