"""Proficiency on the subject page: LapSim's two consecutive trials, meeting the site's
proficiency standard; where the standard cannot be set, no verdict, only the surgeons' range
described (and ranges that say what they rest on)."""

from __future__ import annotations

from forceskill.analysis.surgeon_range import surgeon_range
from forceskill.services.assessment.reports import proficiency

CUT = {"set": True, "cut": 0.95, "low": 0.9, "high": 1.0, "expert_side": "above", "reason": None}
UNSET = {
    "set": False,
    "reason": "the standard cannot be set yet: it needs at least 15 expert trials, there are 2",
}


def test_two_consecutive_trials_meeting_the_standard_make_a_subject_proficient():
    mark = surgeon_range([1.0, 1.2, 0.8, 1.1, 0.9, 1.0])  # n = 6: not indicative
    assert mark is not None and mark.n == 6 and not mark.indicative
    assert (mark.low, mark.high) == (0.8, 1.2) and mark.caveat is None
    labels = ["t1", "t2", "t3", "t4"]
    result = proficiency(labels, [0.5, 1.0, 0.5, 1.05], mark, "Energy", CUT)
    assert result["meets"] == [False, True, False, True] and result["standard_set"] is True
    assert result["proficient"] is False
    assert "Not yet proficient on Energy: 2 of 4 trials meet the site's" in result["sentence"]
    result = proficiency(labels, [0.5, 1.0, 1.05, 0.5], mark, "Energy", CUT)
    assert result["proficient"] is True and result["since"] == "t3"
    assert result["sentence"].startswith("Proficient on Energy since trial t3")
    assert result["range"] == mark.to_dict()
    assert result["inside"] == [False, True, True, False]  # the range, described


def test_without_a_standard_there_is_no_verdict_and_the_range_is_only_described():
    mark = surgeon_range([-1.0, -0.6])
    assert mark is not None and mark.n == 2 and mark.indicative
    result = proficiency(["a", "b"], [-0.8, -0.7], mark, "Abruptness", UNSET)
    assert result["inside"] == [True, True] and result["proficient"] is False
    assert result["meets"] == [None, None] and result["standard_set"] is False
    assert result["sentence"] == (
        "Proficiency on Abruptness cannot be judged yet: the site's proficiency standard needs "
        "at least 15 expert trials, there are 2. 2 of 2 trials lie inside the surgeons' range, "
        "which describes their trials and is no standard."
    )
    assert mark.caveat is not None and mark.caveat.startswith("Two surgeon trials are a thin")


def test_beyond_both_surgeons_is_outside_however_far_apart_they_are():
    """Issue 22 (4): with two surgeon trials at -2.16 and -0.68, -0.44 lies beyond both; their
    mean +- 2 SD (-3.51 to 0.67) called it inside while the trial report said away."""
    mark = surgeon_range([-2.16, -0.68])
    assert mark is not None
    level = proficiency(["a", "b"], [-0.44, -0.44], mark, "Abruptness", UNSET)
    assert level["inside"] == [False, False]
