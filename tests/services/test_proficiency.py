"""Proficiency (LapSim's two consecutive trials, counted inside the surgeons' range every page
states) and ranges that say what they rest on."""

from __future__ import annotations

from forceskill.analysis.surgeon_range import surgeon_range
from forceskill.services.assessment.reports import proficiency


def test_two_consecutive_trials_inside_the_range_make_a_subject_proficient():
    mark = surgeon_range([1.0, 1.2, 0.8, 1.1, 0.9, 1.0])  # n = 6: not indicative
    assert mark is not None and mark.n == 6 and not mark.indicative
    assert (mark.low, mark.high) == (0.8, 1.2) and mark.caveat is None
    labels = ["t1", "t2", "t3", "t4"]
    result = proficiency(labels, [3.0, 1.0, 3.0, 1.05], mark, "Energy")
    assert result["inside"] == [False, True, False, True]
    assert result["proficient"] is False
    assert "Not yet proficient on Energy: 2 of 4 trials" in result["sentence"]
    result = proficiency(labels, [3.0, 1.0, 1.05, 3.0], mark, "Energy")
    assert result["proficient"] is True and result["since"] == "t3"
    assert result["sentence"].startswith("Proficient on Energy since trial t3")
    assert result["range"] == mark.to_dict()


def test_one_trial_is_never_proficient_and_few_surgeon_trials_are_a_thin_yardstick():
    mark = surgeon_range([-1.0, -0.6])
    assert mark is not None and mark.n == 2 and mark.indicative
    result = proficiency(["only"], [-0.8], mark, "Abruptness")
    assert result["inside"] == [True] and result["proficient"] is False
    assert result["sentence"] == (
        "Not yet proficient on Abruptness: 1 of 1 trials inside the surgeons' range; "
        "proficiency needs two consecutive ones."
    )
    assert mark.caveat is not None and mark.caveat.startswith("Two surgeon trials are a thin")


def test_beyond_both_surgeons_is_outside_however_far_apart_they_are():
    """Issue 22 (4): with two surgeon trials at -2.16 and -0.68, -0.44 lies beyond both; their
    mean +- 2 SD (-3.51 to 0.67) called it inside while the trial report said away."""
    mark = surgeon_range([-2.16, -0.68])
    assert mark is not None
    assert proficiency(["a", "b"], [-0.44, -0.44], mark, "Abruptness")["inside"] == [False, False]
