"""The learning curve: its parameters on a noiseless learner, the coverage of its 95 % intervals
on seeded noisy learners of both families, and its refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from forceskill.analysis.learning_curve import CurveError, fit_learning_curve


def test_noiseless_exponential_learner_is_recovered() -> None:
    t = np.arange(1, 16)
    curve = fit_learning_curve(2.5 - 1.5 * np.exp(-0.3 * (t - 1)))
    assert (curve.plateau, curve.gain, curve.rate) == pytest.approx((2.5, 1.5, 0.3), rel=1e-6)
    assert curve.trials_to_plateau == pytest.approx(1 + math.log(20) / 0.3)
    np.testing.assert_allclose(curve.fitted, 2.5 - 1.5 * np.exp(-0.3 * (t - 1)), atol=1e-6)


def test_noiseless_inverse_power_learner_is_recovered() -> None:
    t = np.arange(1, 16)
    curve = fit_learning_curve(3.0 - 2.0 * t**-0.8, "inverse power")
    assert (curve.plateau, curve.rate) == pytest.approx((3.0, 0.8), rel=1e-6)
    assert curve.trials_to_plateau == pytest.approx(20 ** (1 / 0.8))


@pytest.mark.parametrize(
    ("family", "truth", "to_plateau"),
    [
        ("exponential", lambda t: 2.5 - 1.5 * np.exp(-0.3 * (t - 1)), 1 + math.log(20) / 0.3),
        ("inverse power", lambda t: 2.5 - 1.5 * t**-0.8, 20 ** (1 / 0.8)),
    ],
)
@pytest.mark.parametrize("trials", [8, 20])
def test_intervals_cover_the_truth_in_at_least_90_percent_of_runs(
    family, truth, to_plateau: float, trials: int
) -> None:
    rng = np.random.default_rng(trials)
    t = np.arange(1, trials + 1)
    runs, plateau_hits, length_hits = 200, 0, 0
    for _ in range(runs):
        curve = fit_learning_curve(truth(t) + rng.normal(0.0, 0.15, trials), family)
        plateau_hits += curve.plateau_interval.low <= 2.5 <= curve.plateau_interval.high
        interval = curve.trials_to_plateau_interval
        length_hits += interval.low <= to_plateau <= interval.high
    assert plateau_hits / runs >= 0.9
    assert length_hits / runs >= 0.9


@pytest.mark.parametrize(
    ("outcomes", "family", "reason"),
    [
        ([1.0, 2.0, 2.5, 2.6], "exponential", "at least 5 trials"),
        ([1.0, 2.0, math.nan, 2.6, 2.7], "exponential", "finite"),
        ([1.0, 2.0, 2.5, 2.6, 2.7], "logistic", "family must be one of"),
    ],
)
def test_refusals_name_the_reason(outcomes: list[float], family, reason: str) -> None:
    with pytest.raises(CurveError, match=reason):
        fit_learning_curve(outcomes, family)
