"""The three CUSUMs against hand-worked sequences, their floor, and the chosen limits' stated
false-signal probability re-estimated by seeded simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from forceskill.analysis.cusum import (
    CusumError,
    bernoulli_cusum,
    bernoulli_limit,
    bernoulli_weights,
    gaussian_cusum,
    gaussian_limit,
)


def _simulated_false_signals(
    weights: tuple[float, float],
    p_failure: float,
    limit: float,
    horizon: int,
    runs: int = 100_000,
    seed: int = 7,
) -> float:
    """Share of seeded runs of the chart (null failure rate) that reach ``limit`` in time."""
    rng = np.random.default_rng(seed)
    level, peak = np.zeros(runs), np.zeros(runs)
    for _ in range(horizon):
        failed = rng.random(runs) < p_failure
        level = np.maximum(0.0, level + np.where(failed, weights[0], weights[1]))
        np.maximum(peak, level, out=peak)
    return float(np.mean(peak >= limit))


def test_bernoulli_cusum_by_hand() -> None:
    # p0 = 0.1, p1 = 0.3: a failure adds ln 3 = 1.0986, a success ln(7/9) = -0.2513
    chart = bernoulli_cusum([1, 1, 0, 1, 0, 0, 0, 0, 0, 0], 0.1, 0.3, limit=3.0)
    f, s = math.log(3), math.log(7 / 9)
    expected = [f, 2 * f, 2 * f + s, 3 * f + s, 3 * f + 2 * s]
    np.testing.assert_allclose(chart.score[:5], expected)
    assert chart.signal == 4  # 3 ln 3 + ln(7/9) = 3.044 >= 3
    assert chart.score[-1] == pytest.approx(max(0.0, 3 * f + 7 * s))


def test_lc_cusum_by_hand() -> None:
    # the LC-CUSUM: a success adds ln(0.9/0.7) = 0.2513, a failure ln(1/3) = -1.0986
    chart = bernoulli_cusum([0, 0, 1, 0, 0, 0, 0], 0.1, 0.3, limit=0.7, learning=True)
    s = math.log(9 / 7)  # and a failure from 2s = 0.503 falls to the floor
    np.testing.assert_allclose(chart.score, [s, 2 * s, 0.0, s, 2 * s, 3 * s, 4 * s])
    assert chart.signal == 6  # 3 x 0.2513 = 0.754 >= 0.7


def test_gaussian_cusum_by_hand() -> None:
    # target 10, SD 2, shift 1 SD: k = 0.5; z = 0, 1.5, 2, -1 -> increments -0.5, 1, 1.5, -1.5
    chart = gaussian_cusum([10, 13, 14, 8], 10.0, 2.0, 1.0, limit=2.4)
    np.testing.assert_allclose(chart.score, [0.0, 1.0, 2.5, 1.0])
    assert chart.signal == 3
    down = gaussian_cusum([10, 7, 6], 10.0, 2.0, 1.0, limit=5.0, direction="down")
    np.testing.assert_allclose(down.score, [0.0, 1.0, 2.5])
    assert down.signal is None


@settings(max_examples=200, deadline=None)
@given(
    outcomes=st.lists(st.integers(0, 1), min_size=1, max_size=60),
    p0=st.floats(0.01, 0.45),
    gap=st.floats(0.05, 0.5),
    learning=st.booleans(),
)
def test_bernoulli_score_is_never_below_zero(
    outcomes: list[int], p0: float, gap: float, learning: bool
) -> None:
    chart = bernoulli_cusum(outcomes, p0, min(p0 + gap, 0.99), limit=2.0, learning=learning)
    assert np.all(chart.score >= 0.0)
    assert chart.signal is None or chart.score[chart.signal - 1] >= 2.0


@settings(max_examples=100, deadline=None)
@given(values=st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=60), shift=st.floats(0.1, 3))
def test_gaussian_score_is_never_below_zero(values: list[float], shift: float) -> None:
    assert np.all(gaussian_cusum(values, 0.0, 5.0, shift, limit=3.0).score >= 0.0)


@settings(max_examples=6, deadline=None)
@given(
    p0=st.sampled_from([0.05, 0.1, 0.2]),
    ratio=st.sampled_from([2.0, 3.0]),
    alpha=st.sampled_from([0.01, 0.05, 0.1]),
    horizon=st.integers(10, 60),
    learning=st.booleans(),
)
def test_chosen_bernoulli_limit_holds_its_false_signal_probability(
    p0: float, ratio: float, alpha: float, horizon: int, learning: bool
) -> None:
    p1 = min(p0 * ratio, 0.9)
    choice = bernoulli_limit(p0, p1, alpha, horizon, learning=learning)
    assert choice.false_signal_probability <= alpha
    runs = 100_000
    simulated = _simulated_false_signals(
        bernoulli_weights(p0, p1, learning=learning),
        p1 if learning else p0,
        choice.limit,
        horizon,
        runs,
    )
    margin = 4 * math.sqrt(alpha * (1 - alpha) / runs)  # 4 standard errors of the simulation
    assert simulated == pytest.approx(choice.false_signal_probability, abs=margin)


def test_bernoulli_limit_is_the_lowest_that_holds() -> None:
    choice = bernoulli_limit(0.1, 0.3, 0.05, 50)
    weights = bernoulli_weights(0.1, 0.3)
    lower = choice.limit - 0.1  # a lower limit lets through more false signals than alpha
    assert _simulated_false_signals(weights, 0.1, lower, 50) > 0.05


def test_gaussian_limit_holds_its_false_signal_probability() -> None:
    choice = gaussian_limit(1.0, 0.05, 30, simulations=20_000, seed=3)
    rng = np.random.default_rng(11)
    level, peak = np.zeros(50_000), np.zeros(50_000)
    for _ in range(30):
        level = np.maximum(0.0, level + rng.standard_normal(level.size) - 0.5)
        np.maximum(peak, level, out=peak)
    assert np.mean(peak >= choice.limit) == pytest.approx(0.05, abs=0.01)
    assert choice.method == "simulation"


@pytest.mark.parametrize(
    ("call", "reason"),
    [
        (lambda: bernoulli_cusum([], 0.1, 0.3, 2.0), "no outcomes"),
        (lambda: bernoulli_cusum([0, 2], 0.1, 0.3, 2.0), "outcome 2 is 2;"),
        (lambda: bernoulli_cusum([0, 1], 0.3, 0.1, 2.0), "must be below"),
        (lambda: bernoulli_cusum([0, 1], 0.0, 0.3, 2.0), "between 0 and 1"),
        (lambda: bernoulli_cusum([0, 1], 0.1, 0.3, math.nan), "positive number"),
        (lambda: bernoulli_limit(0.1, 0.3, 0.05, 0), "horizon"),
        (lambda: bernoulli_limit(0.1, 0.3, 1.5, 10), "alpha"),
        (lambda: gaussian_cusum([1.0, math.inf], 0.0, 1.0, 1.0, 2.0), "finite"),
        (lambda: gaussian_cusum([1.0], 0.0, 0.0, 1.0, 2.0), "SD"),
    ],
)
def test_refusals_name_the_reason(call, reason: str) -> None:
    with pytest.raises(CusumError, match=reason):
        call()
