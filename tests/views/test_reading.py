"""The plain-language reading of a fit and the descriptive metrics with units."""

from __future__ import annotations

import pytest

from forceskill.views.reading import coverage_reading, metric_rows, model_reading
from forceskill.views.style import FigureInputError

FIT = {
    "means": [0.2, 1.0],
    "stationary": [0.18, 0.82],
    "dwell_time_s": [0.4, 1.3],
    "transmat": [[0.9, 0.1], [0.025, 0.975]],
    "n_best": 8,
    "n_starts": 8,
}


def test_reading_speaks_to_the_trainee_about_force_levels_and_drops():
    first, second, third = model_reading(FIT, damping=0.5, force_scale=10.0, unit="newton")
    assert "working force (about 5.00 N) 82 % of the time" in first
    assert "lower force (about 1.00 N) 18 %" in first
    assert second.startswith("Your force dropped suddenly on average every 1.3 s")
    assert third.startswith("The model describes this trial consistently (8 of 8")
    assert not any("optimum" in s or "regime" in s for s in (first, second, third))


def _position(name, value, low, high, toward, n=2):
    return {
        "name": name,
        "value": value,
        "surgeon_min": low,
        "surgeon_max": high,
        "toward_surgeons": toward,
        "n_surgeon_trials": n,
    }


def test_one_concrete_suggestion_compared_with_the_surgeons():
    positions = [
        _position("abruptness", 1.4, -1.2, -0.4, False),
        _position("amplitude", 0.3, 0.1, 0.2, False),  # further out for abruptness
        _position("energy", 3.0, -1.0, 1.0, None),  # no direction the reference supports
    ]
    sentences = model_reading(
        FIT,
        damping=0.5,
        force_scale=1.0,
        unit="normalised",
        positions=positions,
        surgeon_drop_every_s=(4.0, 6.5),
    )
    assert "the surgeons' every 4.0 to 6.5 s" in sentences[1]
    (advice,) = [s for s in sentences if s.startswith("Try this")]
    assert "keep the blade moving at one even pace" in advice
    assert "Abruptness is where you differ most" in advice
    assert "yours 1.40, theirs -1.20 to -0.40; 2 surgeon trials, indicative only" in advice
    inside = [_position("abruptness", -0.8, -1.2, -0.4, True)]
    quiet = model_reading(FIT, damping=0.5, force_scale=1.0, unit="normalised", positions=inside)
    assert not any(s.startswith("Try this") for s in quiet)


def test_an_unstable_fit_is_said_plainly_and_names_the_incisions():
    def stability(n_best: int, incisions=()) -> str:
        fit = FIT | {"n_best": n_best}
        return model_reading(
            fit, damping=0.5, force_scale=1.0, unit="normalised", unstable_incisions=incisions
        )[-1]

    assert "consistently (4 of 8" in stability(4)
    assert "could not settle on one description" in stability(3)
    assert "No single incision stands out" in stability(3)
    assert "Incisions 3 and 7 are unlike the rest" in stability(2, [3, 7])
    assert "Incision 5 is unlike the rest" in stability(2, [5])
    assert "Incision" not in stability(8, [5])  # a stable fit needs no suspects
    with pytest.raises(FigureInputError, match="two-regime"):
        model_reading(FIT | {"means": [0.1, 0.5, 1.0]}, damping=0.5, force_scale=1, unit="newton")


def test_coverage_sentence():
    text = coverage_reading(
        {"band_coverage": 0.686, "range_coverage": 0.875, "mean_inside": 0.99, "n_synthetic": 200}
    )
    assert "cover 69 %" in text and "88 % of its min-max" in text and "(200 draws)" in text


def test_metric_units_follow_the_force_unit():
    metrics = {
        "mean_force": 3.0,
        "scaled_force": 0.5,
        "mean_abs_derivative": 2.0,
        "force_integral": 1.5,
    }
    rows = {r["name"]: r["unit"] for r in metric_rows(metrics, "newton")}
    assert rows == {
        "mean_force": "N",
        "scaled_force": "1",
        "mean_abs_derivative": "N/s",
        "force_integral": "N s",
    }
    assert metric_rows(metrics, "normalised")[0]["unit"] == "F_ref"
    with pytest.raises(FigureInputError):
        metric_rows(metrics, "kg")
