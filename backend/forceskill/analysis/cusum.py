"""Sequential tests of a trainee's outcomes: Bernoulli CUSUM, LC-CUSUM and Gaussian CUSUM.

Each chart adds one weight per trial to a score floored at 0 and signals when the score reaches
its limit ``h``:

- **Bernoulli CUSUM** (Steiner et al. 2000; Biau et al., Br J Surg 2008): outcomes 1 (failure)
  and 0 (success), acceptable failure rate ``p0``, unacceptable ``p1 > p0``; a failure adds
  ``ln(p1/p0)``, a success ``ln((1-p1)/(1-p0))``. A signal says performance has deteriorated to
  ``p1`` (or, after proficiency, relapsed).
- **LC-CUSUM** (Biau et al., Stat Med 2010): the same outcomes with the hypotheses turned round,
  H0 the unacceptable ``p1`` and H1 the acceptable ``p0``; a failure adds ``ln(p0/p1)``, a
  success ``ln((1-p0)/(1-p1))``. A signal says the learner has left the inadequate state.
- **Gaussian CUSUM** (Page 1954) of a continuous outcome standardised by a target and an SD:
  ``z - k`` per trial with the reference value ``k`` half the shift to detect (in SDs).

The limit is given, or chosen as the smallest one whose probability of a false signal within a
horizon of trials stays at most ``alpha`` when the null holds. For the Bernoulli charts this
probability is computed exactly: the score's distribution over the distinct values it can take
is carried through the horizon as a Markov chain with the signal absorbing (Brook & Evans 1972,
without their discretisation: two weights reach few distinct scores below the limit). For the
Gaussian chart the limit is the ``1 - alpha`` quantile of the chart's maximum over the horizon
in seeded simulations of in-control trials.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

MAX_HORIZON = 1_000
"""Longest horizon a limit is chosen for (trials)."""

Direction = Literal["up", "down"]


class CusumError(ValueError):
    """Outcomes or settings a chart cannot use, with the reason."""


@dataclass(frozen=True)
class CusumChart:
    """A chart over a trainee's trials.

    Attributes
    ----------
    score : ndarray, shape (n,)
        The score after each trial (never below 0).
    limit : float
        The limit ``h`` the score is compared with.
    signal : int or None
        The 1-based trial at which the score first reached the limit, or None.
    """

    score: NDArray[np.float64]
    limit: float
    signal: int | None


@dataclass(frozen=True)
class LimitChoice:
    """A limit chosen for a stated false-signal probability over a stated horizon.

    ``false_signal_probability`` is the probability, when the null holds, of a signal within
    ``horizon`` trials at this limit, by ``method`` ("exact (Markov chain)" or "simulation").
    """

    limit: float
    alpha: float
    horizon: int
    false_signal_probability: float
    method: str


def _check_rates(p0: float, p1: float) -> None:
    for name, value in (("acceptable", p0), ("unacceptable", p1)):
        if not (math.isfinite(value) and 0.0 < value < 1.0):
            raise CusumError(f"the {name} failure rate must be between 0 and 1, got {value!r}")
    if not p0 < p1:
        raise CusumError(
            f"the acceptable failure rate ({p0}) must be below the unacceptable one ({p1})"
        )


def _check_limit(limit: float) -> None:
    if not (math.isfinite(limit) and limit > 0):
        raise CusumError(f"the limit must be a positive number, got {limit!r}")


def _check_choice(alpha: float, horizon: int) -> None:
    if not (math.isfinite(alpha) and 0.0 < alpha < 1.0):
        raise CusumError(f"alpha must be between 0 and 1, got {alpha!r}")
    if not 1 <= horizon <= MAX_HORIZON:
        raise CusumError(f"the horizon must be 1 to {MAX_HORIZON} trials, got {horizon}")


def binary_outcomes(outcomes: ArrayLike) -> NDArray[np.int64]:
    """Outcomes as an array of 0 (success) and 1 (failure); anything else is refused."""
    values = np.asarray(outcomes, dtype=float).ravel()
    if values.size == 0:
        raise CusumError("there are no outcomes")
    bad = np.flatnonzero(~np.isin(values, (0.0, 1.0)))
    if bad.size:
        raise CusumError(
            f"outcome {bad[0] + 1} is {values[bad[0]]:g}; outcomes are 1 (failure) or 0 (success)"
        )
    return values.astype(np.int64)


def bernoulli_weights(p0: float, p1: float, *, learning: bool = False) -> tuple[float, float]:
    """(failure weight, success weight): the CUSUM's, or the LC-CUSUM's with ``learning``."""
    _check_rates(p0, p1)
    failure, success = math.log(p1 / p0), math.log((1.0 - p1) / (1.0 - p0))
    return (-failure, -success) if learning else (failure, success)


def _run(increments: NDArray[np.float64], limit: float) -> CusumChart:
    score = np.empty(increments.size)
    level = 0.0
    for i, step in enumerate(increments.tolist()):
        level = max(0.0, level + step)
        score[i] = level
    hits = np.flatnonzero(score >= limit)
    return CusumChart(score, float(limit), int(hits[0]) + 1 if hits.size else None)


def bernoulli_cusum(
    outcomes: ArrayLike, p0: float, p1: float, limit: float, *, learning: bool = False
) -> CusumChart:
    """The Bernoulli CUSUM (or the LC-CUSUM with ``learning``) of outcomes 1/0 at ``limit``."""
    _check_limit(limit)
    failure, success = bernoulli_weights(p0, p1, learning=learning)
    values = binary_outcomes(outcomes)
    return _run(np.where(values == 1, failure, success), limit)


def _signal_probability(
    up: float, down: float, p_up: float, limit: float, horizon: int
) -> tuple[float, float]:
    """P(a chart from 0 with weights ``up`` (prob ``p_up``) and ``down`` reaches ``limit``
    within ``horizon`` trials), and the lowest score it reaches at or above the limit.

    Exact: the distinct scores below the limit are carried with their probabilities (equal
    scores merged to 1e-9), the limit absorbing.
    """
    values, probs = np.zeros(1), np.ones(1)
    absorbed, lowest_hit = 0.0, math.inf
    for _ in range(horizon):
        scores = np.maximum(0.0, np.concatenate([values + up, values + down]))
        weights = np.concatenate([probs * p_up, probs * (1.0 - p_up)])
        hit = scores >= limit
        if hit.any():
            absorbed += float(weights[hit].sum())
            lowest_hit = min(lowest_hit, float(scores[hit].min()))
        values, merged = np.unique(np.round(scores[~hit], 9), return_inverse=True)
        probs = np.bincount(merged, weights=weights[~hit], minlength=values.size)
        if values.size == 0:
            break
    return absorbed, lowest_hit


def bernoulli_limit(
    p0: float, p1: float, alpha: float, horizon: int, *, learning: bool = False
) -> LimitChoice:
    """The lowest limit whose false-signal probability within ``horizon`` is at most ``alpha``.

    The null is the acceptable rate ``p0`` for the CUSUM (a false deterioration alarm) and the
    unacceptable ``p1`` for the LC-CUSUM (competence declared while still inadequate). The
    probability only changes at scores the chart can reach, so the limit returned lies halfway
    between the highest reachable score it lets through and the next: rounding cannot move it.
    """
    _check_choice(alpha, horizon)
    failure, success = bernoulli_weights(p0, p1, learning=learning)
    p_failure = p1 if learning else p0
    up = max(failure, success)
    p_up = p_failure if failure > 0 else 1.0 - p_failure

    def probability(limit: float) -> float:
        return _signal_probability(up, min(failure, success), p_up, limit, horizon)[0]

    low, high = 0.0, up  # beyond up * horizon no chart can signal, so the doubling ends
    while probability(high) > alpha:
        low, high = high, 2.0 * high
    while high - low > 1e-9 * high:
        middle = 0.5 * (low + high)
        low, high = (low, middle) if probability(middle) <= alpha else (middle, high)
    held, next_score = _signal_probability(up, min(failure, success), p_up, high, horizon)
    limit = high if math.isinf(next_score) else 0.5 * (high + next_score)
    return LimitChoice(limit, alpha, horizon, held, "exact (Markov chain)")


def gaussian_cusum(
    values: ArrayLike,
    target: float,
    sd: float,
    shift: float,
    limit: float,
    *,
    direction: Direction = "up",
) -> CusumChart:
    """Page's CUSUM of ``(x - target) / sd`` against a shift of ``shift`` SDs up or down."""
    _check_limit(limit)
    x = np.asarray(values, dtype=float).ravel()
    if x.size == 0 or not np.all(np.isfinite(x)):
        raise CusumError("the values must be finite numbers, at least one")
    if not (math.isfinite(target) and math.isfinite(sd) and sd > 0):
        raise CusumError("the target must be finite and the SD a positive number")
    if not (math.isfinite(shift) and shift > 0):
        raise CusumError(f"the shift to detect must be a positive number of SDs, got {shift!r}")
    if direction not in ("up", "down"):
        raise CusumError(f"direction must be 'up' or 'down', got {direction!r}")
    z = (x - target) / sd
    return _run((z if direction == "up" else -z) - shift / 2.0, limit)


def gaussian_limit(
    shift: float, alpha: float, horizon: int, *, simulations: int = 20_000, seed: int = 0
) -> LimitChoice:
    """The ``1 - alpha`` quantile of the chart's maximum over ``horizon`` in-control trials.

    In-control trials are standard normal; ``simulations`` seeded runs estimate the quantile,
    and the reported probability is the share of those runs that reach the limit.
    """
    _check_choice(alpha, horizon)
    if not (math.isfinite(shift) and shift > 0):
        raise CusumError(f"the shift to detect must be a positive number of SDs, got {shift!r}")
    if not 100 <= simulations <= 1_000_000:
        raise CusumError("simulations must be 100 to 1,000,000")
    rng = np.random.default_rng(seed)
    level = np.zeros(simulations)
    peak = np.zeros(simulations)
    for _ in range(horizon):
        level = np.maximum(0.0, level + rng.standard_normal(simulations) - shift / 2.0)
        np.maximum(peak, level, out=peak)
    limit = float(np.quantile(peak, 1.0 - alpha, method="higher"))
    if limit == 0.0:  # most runs never rise: the chart must rise to signal at all
        limit = float(peak[peak > 0].min())
    share = float(np.mean(peak >= limit))
    return LimitChoice(limit, alpha, horizon, share, "simulation")
