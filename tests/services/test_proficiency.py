"""Proficiency (LapSim: two consecutive trials inside the experts' mean +- 2 SD) and benchmarks
that say what they rest on and stay on each expert's scale."""

from __future__ import annotations

import pytest

from forceskill.services.assessment.reports import _benchmark, proficiency


def test_two_consecutive_trials_inside_the_band_make_a_subject_proficient():
    mark = _benchmark([1.0, 1.2, 0.8, 1.1, 0.9, 1.0])  # n = 6: not indicative
    assert mark.n == 6 and not mark.indicative
    assert mark.low == pytest.approx(1.0 - 2 * 0.1414, abs=1e-3)
    labels = ["t1", "t2", "t3", "t4"]
    result = proficiency(labels, [3.0, 1.0, 3.0, 1.05], mark, "Energy")
    assert result["inside"] == [False, True, False, True]
    assert result["proficient"] is False
    assert "Not yet proficient on Energy: 2 of 4 trials" in result["sentence"]
    result = proficiency(labels, [3.0, 1.0, 1.05, 3.0], mark, "Energy")
    assert result["proficient"] is True and result["since"] == "t3"
    assert result["sentence"].startswith("Proficient on Energy since trial t3")
    assert "indicative" not in result["sentence"]


def test_one_trial_is_never_proficient_and_few_surgeon_trials_are_indicative():
    mark = _benchmark([-1.0, -0.6])
    assert mark.n == 2 and mark.indicative
    result = proficiency(["only"], [-0.8], mark, "Abruptness")
    assert result["inside"] == [True] and result["proficient"] is False
    assert "from 2 surgeon trials, indicative only" in result["sentence"]


def test_a_score_benchmark_stays_on_the_experts_scale():
    mark = _benchmark([2.6, 3.0], (0.0, 3.0))
    assert mark.mean == pytest.approx(2.8)
    assert mark.high == 3.0 and mark.low >= 0.0
    assert mark.to_dict()["indicative"] is True
