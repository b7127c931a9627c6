"""Permutation p-values, Holm's correction, CV+ intervals and their coverage, leave-subject-out
folds, and the raters' yardstick on the shipped cohort."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sklearn.metrics import cohen_kappa_score

from forceskill import reference_data
from forceskill.analysis.inference import (
    InferenceError,
    cv_plus,
    holm,
    permutation_p,
    subject_folds,
)
from forceskill.analysis.rater_yardstick import (
    YardstickError,
    quadratic_kappa,
    rater_yardstick,
)


def test_permutation_p_counts_the_observed_as_one_shuffle() -> None:
    assert permutation_p(0.5, [0.4, 0.6, 0.7, 0.5]) == pytest.approx(3 / 5)
    assert permutation_p(0.1, [0.4, 0.6]) == pytest.approx(1 / 3)  # never 0
    with pytest.raises(InferenceError):
        permutation_p(math.nan, [0.4])


def test_holm_by_hand() -> None:
    # sorted 0.005 0.01 0.03 0.04 times 4 3 2 1 = 0.02 0.03 0.06 0.04, then running maximum
    adjusted = holm([0.01, 0.04, 0.03, 0.005])
    np.testing.assert_allclose(adjusted, [0.03, 0.06, 0.06, 0.02])
    assert holm([0.6, 0.9])[1] == 1.0
    with pytest.raises(InferenceError):
        holm([1.2])


def test_jackknife_plus_covers_about_its_level_and_at_least_its_guarantee() -> None:
    rng = np.random.default_rng(3)
    n, runs, level, held = 18, 1500, 0.8, 0
    for _ in range(runs):
        x = rng.uniform(0, 3, n + 1)
        y = 0.5 * x + rng.normal(0, 0.5, n + 1)
        design = np.column_stack([np.ones(n + 1), x])
        predictions, residuals = [], []
        for i in range(n):
            keep = np.delete(np.arange(n), i)
            beta = np.linalg.lstsq(design[keep], y[keep], rcond=None)[0]
            residuals.append(abs(y[i] - design[i] @ beta))
            predictions.append(design[n] @ beta)
        interval = cv_plus(predictions, residuals, level, bounds=(-10.0, 10.0))
        held += interval.low <= y[n] <= interval.high
    assert interval.guaranteed == pytest.approx(0.6)
    assert held / runs >= 0.75  # near its nominal 80 %, far above the guaranteed 60 %


def test_cv_plus_order_statistics_and_bounds() -> None:
    interval = cv_plus([1.0, 1.2, 0.8, 1.1], [0.2, 0.1, 0.3, 0.4], 0.6, bounds=(0.0, 3.0))
    # n = 4, alpha = 0.4: the 2nd smallest of mu - r and the 3rd smallest of mu + r
    assert (interval.low, interval.high) == pytest.approx((0.7, 1.3))
    wide = cv_plus([1.0, 1.2], [0.2, 0.1], 0.9, bounds=(0.0, 3.0))
    assert (wide.low, wide.high) == (0.0, 3.0)  # too few trials for 90 %: the scale's ends
    unequal = cv_plus([1.0, 1.2, 0.8], [0.2, 0.1, 0.3], 0.5, bounds=(0, 3), fold_sizes=[2, 1])
    assert unequal.guaranteed is None
    equal = cv_plus([1.0] * 6, [0.1] * 6, 0.8, bounds=(0, 3), fold_sizes=[2, 2, 2])
    assert equal.guaranteed == pytest.approx(0.6 - min(2 * (2 / 3) / 3, (1 - 0.5) / 4))


def test_subject_folds_keep_each_subjects_trials_together() -> None:
    folds = subject_folds(["A", "B", "A", "C", "B"])
    assert [f.tolist() for f in folds] == [[0, 2], [1, 4], [3]]
    with pytest.raises(InferenceError, match="two subjects"):
        subject_folds(["A", "A"])


def test_quadratic_kappa_equals_the_categorical_one_on_whole_points() -> None:
    x, y = [0, 1, 2, 3, 2, 1, 0, 3], [0, 2, 2, 3, 1, 1, 1, 2]
    assert quadratic_kappa(x, y) == pytest.approx(cohen_kappa_score(x, y, weights="quadratic"))
    assert quadratic_kappa([1, 1], [1, 1]) is None


def test_rater_yardstick_on_the_shipped_cohort() -> None:
    trials = reference_data.load_trials()
    experts = sorted(trials[0].scores)
    scores = {
        e: [math.nan if t.scores.get(e) is None else t.scores[e] for t in trials] for e in experts
    }
    yardstick = {r.expert: r for r in rater_yardstick(scores)}
    assert set(yardstick) == {"A", "B", "C", "D"}
    # one expert against the mean of the other three errs by 0.60-0.82 (issue 23's re-derivation)
    assert min(r.mae for r in yardstick.values()) == pytest.approx(0.6)
    assert max(r.mae for r in yardstick.values()) == pytest.approx(0.8222, abs=1e-4)
    assert all(r.n == 15 for r in yardstick.values())
    with pytest.raises(YardstickError, match="two experts"):
        rater_yardstick({"A": [1, 2, 3]})
