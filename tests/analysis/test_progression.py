"""Proficiency, relapse and stuck from one trainee's outcomes (analysis/progression.py), against
sequences worked by hand."""

from __future__ import annotations

import math

import pytest

from forceskill.analysis.progression import is_stuck, proficient_at, progression

P0, P1 = 0.1, 0.5
FAIL, PASS = math.log(P1 / P0), math.log((1 - P1) / (1 - P0))  # 1.609, -0.588


def test_proficiency_is_the_trial_completing_the_first_streak():
    assert proficient_at([1, 0, 0, 1, 0, 0, 0, 1], 3) == 7
    assert proficient_at([1, 0, 0, 1, 0, 0], 3) is None
    assert proficient_at([0], 1) == 1
    with pytest.raises(ValueError):
        proficient_at([0], 0)


def test_stuck_is_no_new_best_in_the_last_window():
    assert is_stuck([1.0, 2.0, 1.5, 1.9, 2.0], 3) is True  # 2.0 ties the best: no new best
    assert is_stuck([1.0, 2.0, 1.5, 2.1, 1.0], 3) is False
    assert is_stuck([1.0, 2.0, 1.5], 3) is False  # too few trials to tell


def test_the_cusum_restarts_at_proficiency_so_a_relapse_is_judged_on_what_follows():
    outcomes = [1, 1, 0, 0, 1, 1]
    p = progression(
        outcomes, [0, 0, 2, 2, 0, 0], streak=2, p0=P0, p1=P1, cusum_limit=3.0, lc_limit=5.0,
        window=3,
    )  # fmt: skip
    assert p.proficient_at == 4
    # before: 1.609, 3.219 (signal at 2), 2.631, 2.042; after: restarted, 1.609, 3.219
    expected = [FAIL, 2 * FAIL, 2 * FAIL + PASS, 2 * FAIL + 2 * PASS, FAIL, 2 * FAIL]
    assert p.cusum_score.tolist() == pytest.approx(expected)
    assert (p.deterioration_at, p.relapse_at) == (2, 6)
    # LC-CUSUM: failures add ln(p0/p1) = -1.609, successes ln((1-p0)/(1-p1)) = 0.588
    assert p.lc_score.tolist() == pytest.approx([0, 0, -PASS, -2 * PASS, 0, 0])
    assert p.competence_at is None and p.stuck is False


def test_a_trainee_never_proficient_and_without_a_new_best_is_stuck():
    p = progression(
        [1, 0, 1, 1, 1], [1.0, 1.5, 1.2, 1.4, 1.5], streak=2, p0=P0, p1=P1, cusum_limit=10.0,
        lc_limit=5.0, window=3,
    )  # fmt: skip
    assert p.proficient_at is None and p.relapse_at is None and p.stuck is True
