"""The progression figures (views/progression.py): limits, signals, plateau and schedules drawn,
a unit on every numeric axis, and empty input refused."""

from __future__ import annotations

import pytest

from forceskill.views import progression
from forceskill.views.style import FigureInputError

CHART = {
    "score": [0.0, 1.6, 3.2],
    "limit": 3.0,
    "signal": {"number": 3, "trial_id": 9, "label": "S-3"},
}


def _axis_titles(figure: dict) -> list[str]:
    return [
        axis["title"]["text"]
        for key, axis in figure["layout"].items()
        if key.startswith(("xaxis", "yaxis")) and axis.get("title", {}).get("text")
    ]


def test_the_cusum_chart_marks_its_limit_and_first_signal():
    figure = progression.cusum_figure([("CUSUM", CHART, "#000000")])
    names = [t["name"] for t in figure["data"]]
    assert "CUSUM: limit h = 3.00" in names and "CUSUM: signal at trial S-3" in names
    star = next(t for t in figure["data"] if t["name"].endswith("S-3"))
    assert (star["x"], star["y"]) == ([3], [3.2])
    assert set(_axis_titles(figure)) == {progression.JUDGED_AXIS, progression.CUSUM_AXIS}
    quiet = progression.cusum_figure([("CUSUM", CHART | {"signal": None}, "#000000")])
    assert "CUSUM: no signal" in [t["name"] for t in quiet["data"]]


def test_the_curve_shows_plateau_interval_threshold_and_experts():
    curve = {
        "fitted": True, "family": "exponential", "plateau": 2.1, "plateau_interval": [1.8, 2.4],
        "curve": [0.5, 1.5, 2.0],
    }  # fmt: skip
    figure = progression.curve_figure(
        [0.4, 1.6, 2.0], curve, threshold=2.0, experts={"mean_score": 1.75, "n": 2}
    )
    names = [t["name"] for t in figure["data"]]
    assert "plateau, 95 % interval" in names and "plateau 2.10" in names
    assert "criterion 2.00" in names and "experts' mean (2 surgeon trials)" in names
    band = figure["data"][0]
    assert sorted(set(band["y"])) == [1.8, 2.4]
    assert "(points, 0-3)" in _axis_titles(figure)[1]


def test_the_outcome_strip_shows_each_trial_and_its_schedule():
    trials = [
        {
            "label": "a",
            "schedule": "continuous",
            "retention_test": False,
            "outcome": {"success": False},
        },
        {"label": "b", "schedule": "faded", "retention_test": False, "outcome": {"success": True}},
        {"label": "c", "schedule": "none", "retention_test": True, "outcome": None},
    ]
    figure = progression.outcome_strip_figure(trials)
    by_name = {t["name"]: t for t in figure["data"]}
    assert by_name["failure"]["x"] == ["a"] and by_name["success"]["x"] == ["b"]
    assert by_name["not judged"]["y"] == ["retention test"]
    assert by_name["schedule"]["y"] == ["continuous", "faded", "none"]


def test_empty_input_is_refused():
    with pytest.raises(FigureInputError):
        progression.cusum_figure([])
    with pytest.raises(FigureInputError):
        progression.outcome_strip_figure([])
    with pytest.raises(FigureInputError):
        progression.trials_to_proficiency_figure([])
