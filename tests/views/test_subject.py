"""Subject report figures: learning curves against the surgeons' range and benchmark."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest
from tests.views.helpers import assert_units_on_axes, plotted

from forceskill.analysis.features import FEATURE_NAMES
from forceskill.views import subject
from forceskill.views.style import FigureInputError

MARK = {"low": -1.0, "high": 1.0, "n": 2}


def test_learning_curve_draws_the_surgeons_range_only():
    figure = subject.learning_curve_figure(
        ["T1", "T2", "T3"],
        {"energy": [0.1, 0.5, 0.9], "confidence": [1.0, 1.1, 1.2]},
        {"energy": MARK},
        title="t",
        y_title="feature (standardised units)",
    )
    assert_units_on_axes(figure)
    trials = [t for t in figure["data"] if t.get("meta") == "trials"]
    assert [t["y"] for t in trials] == [[0.1, 0.5, 0.9], [1.0, 1.1, 1.2]]
    (band,) = figure["layout"]["shapes"]  # only energy has a range; no second band beside it
    assert (band["y0"], band["y1"]) == (-1.0, 1.0)
    names = [t["name"] for t in figure["data"] if t.get("meta") != "trials"]
    assert names == ["subject", "surgeons' range (lowest to highest of 2 surgeon trials)"]


def test_learning_curve_refuses_mismatched_series():
    with pytest.raises(FigureInputError, match="2 values for 3 trials"):
        subject.learning_curve_figure(
            ["a", "b", "c"], {"energy": [1.0, 2.0]}, {}, title="t", y_title="y (1)"
        )
    with pytest.raises(FigureInputError, match="at least one analysed trial"):
        subject.learning_curve_figure([], {}, {}, title="t", y_title="y (1)")


@dataclass
class _Trial:
    label: str
    features: dict[str, float]
    predictions: list[dict] = field(default_factory=list)
    profiles_normalised: list[list[float]] = field(default_factory=list)


@dataclass
class _Mark:
    values: dict[str, float]

    def to_dict(self) -> dict[str, float]:
        return self.values


@dataclass
class _Report:
    trials: list[_Trial]
    dt: float = 1 / 30
    feature_benchmarks: dict = field(default_factory=dict)
    score_predictors: dict = field(default_factory=dict)
    score_benchmarks: dict = field(default_factory=dict)


def _trial(label: str, shift: float) -> _Trial:
    prediction = {"score": 1.0 + shift, "low": 0.5 + shift, "high": 1.5 + shift}
    return _Trial(
        label,
        {n: shift + k for k, n in enumerate(FEATURE_NAMES)},
        {"A": prediction},
        [[0.0, 0.2 + shift, 0.4], [0.0, 0.3, 0.5 + shift]],
    )


def test_subject_figures_compare_first_and_latest():
    report = _Report(
        [_trial("S-1", 0.0), _trial("S-2", 0.5)],
        feature_benchmarks={n: _Mark(MARK) for n in FEATURE_NAMES},
        score_predictors={
            "A": {"method": "nearest_neighbour", "space": ["amplitude"], "held_out_mae": 0.5}
        },
        score_benchmarks={"A": _Mark(MARK)},
    )
    figures = subject.subject_figures(report)
    assert set(figures) == {
        "feature_curve",
        "score_curve",
        "first_latest_profiles",
        "first_latest_features",
    }
    for figure in figures.values():
        assert plotted(figure) > 0
        assert_units_on_axes(figure)
    score = next(t for t in figures["score_curve"]["data"] if t.get("meta") == "trials")
    assert score["y"] == [1.0, 1.5] and score["error_y"]["array"] == [0.5, 0.5]
    latest = next(
        t for t in figures["first_latest_features"]["data"] if "latest" in t.get("name", "")
    )
    assert latest["x"] == [0.5 + k for k in range(6)]


def test_subject_without_trials_has_no_figures():
    assert subject.subject_figures(_Report([])) == {}
