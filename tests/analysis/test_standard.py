"""The proficiency standard: the density crossing by hand, the contrasting-groups interval's
coverage of the true crossing on seeded novices and experts, Howe's tolerance interval, and the
refusal to set a standard from too few trials."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from forceskill.analysis.standard import (
    MIN_GROUP,
    StandardError,
    contrasting_groups,
    density_crossing,
    tolerance_interval,
)


def test_density_crossing_by_hand() -> None:
    assert float(density_crossing(1.0, 0.5, 3.0, 0.5)) == pytest.approx(2.0)  # equal SDs
    crossing = float(density_crossing(1.0, 0.6, 2.5, 0.4))
    assert 1.0 < crossing < 2.5
    novice, expert = stats.norm(1.0, 0.6), stats.norm(2.5, 0.4)
    assert novice.pdf(crossing) == pytest.approx(expert.pdf(crossing))


@pytest.mark.parametrize(
    ("novice", "expert"),
    [((1.0, 0.6), (2.5, 0.4)), ((1.0, 0.5), (2.0, 0.5)), ((3.0, 1.0), (1.0, 0.3))],
)
def test_the_interval_holds_the_true_crossing_in_at_least_90_percent_of_runs(
    novice: tuple[float, float], expert: tuple[float, float]
) -> None:
    truth = float(density_crossing(*novice, *expert))
    rng = np.random.default_rng(20)
    runs, hits = 400, 0
    for seed in range(runs):
        standard = contrasting_groups(
            rng.normal(*novice, 20), rng.normal(*expert, 20), resamples=2000, seed=seed
        )
        hits += standard.low <= truth <= standard.high
    assert hits / runs >= 0.9


def test_experts_side_follows_their_mean() -> None:
    rng = np.random.default_rng(1)
    lower = contrasting_groups(rng.normal(3, 1, 20), rng.normal(1, 0.3, 20))
    assert lower.expert_side == "below" and lower.low <= lower.cut <= lower.high
    higher = contrasting_groups(rng.normal(1, 0.5, 20), rng.normal(2, 0.5, 20))
    assert higher.expert_side == "above"


def test_tolerance_interval_covers_its_share_with_its_confidence() -> None:
    rng = np.random.default_rng(5)
    runs, held = 400, 0
    for _ in range(runs):
        interval = tolerance_interval(rng.normal(0.0, 1.0, 20), coverage=0.9, confidence=0.95)
        held += stats.norm.cdf(interval.high) - stats.norm.cdf(interval.low) >= 0.9
    assert held / runs >= 0.93  # Howe's k: about 95 % of intervals hold 90 % of the population


def test_too_few_experts_cannot_set_a_standard() -> None:
    two_surgeons = [1.2, 1.5]
    with pytest.raises(StandardError, match=f"cannot be set yet: it needs at least {MIN_GROUP}"):
        contrasting_groups(np.linspace(0, 1, 20), two_surgeons)
    with pytest.raises(StandardError, match="cannot be set yet"):
        tolerance_interval(two_surgeons)
    with pytest.raises(StandardError, match="finite"):
        tolerance_interval([*range(19), math.nan])
    with pytest.raises(StandardError, match="all equal"):
        tolerance_interval([1.0] * 20)
