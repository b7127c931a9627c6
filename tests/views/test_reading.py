"""The plain-language reading of a fit and the descriptive metrics with units."""

from __future__ import annotations

import pytest

from forceskill.views.reading import (
    coverage_reading,
    expert_answers_note,
    metric_rows,
    model_reading,
    prediction_headline,
)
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
    assert (
        "yours 1.40, the surgeons' range -1.20 to -0.40, from 2 surgeon trials, a thin yardstick"
        in advice
    )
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


def _answer(score, *, beats=True, extrapolated=False, outside=(), mae=0.67, base=0.70):
    return {
        "score": score,
        "low": max(score - 0.75, 0.0),
        "high": min(score + 0.75, 3.0),
        "level": 0.8,
        "beats_baseline": beats,
        "extrapolated": extrapolated,
        "outside": list(outside),
        "loo_mae": mae,
        "baseline_mae": base,
        "spearman": 0.02,
        "interval_coverage": 0.67,
        "statement": None if beats else f"force does not predict this score ({mae} vs {base})",
    }


def test_the_consensus_that_beats_its_baseline_is_the_headline_with_its_interval():
    headline = prediction_headline({"consensus": _answer(2.0), "A": _answer(1.0)})
    assert headline["shown"] is True and headline["reason"] is None
    assert (headline["score"], headline["low"], headline["high"]) == (2.0, 1.25, 2.75)
    assert headline["sentence"] == "Predicted consensus score 2.0 of 3 (80 % interval 1.2 to 2.8)."
    assert "off by 0.67 points on average against 0.70 for always guessing" in headline["basis"]
    assert "held the consensus for 67 %" in headline["basis"]
    assert "Spearman +0.02 (0 is chance, 1 perfect)" in headline["basis"]


def test_a_consensus_that_does_not_hold_is_no_headline_and_says_why():
    worse = prediction_headline({"consensus": _answer(2.0, beats=False, mae=0.8, base=0.7)})
    assert worse == {
        "shown": False,
        "sentence": "No predicted score is shown.",
        "reason": "force does not predict this score (0.8 vs 0.7)",
    }
    beyond = prediction_headline(
        {"consensus": _answer(2.0, outside=[{"name": "pc1", "side": "above"}])}
    )
    assert beyond["shown"] is False
    assert beyond["reason"] == (
        "this trial lies outside the reference trials on pc1 (above), so its predicted score "
        "would be an extrapolation"
    )
    hull = prediction_headline({"consensus": _answer(2.0, extrapolated=True)})
    assert hull["shown"] is False and "span of the rated reference trials" in hull["reason"]
    assert "too few rated trials" in prediction_headline({"A": _answer(1.0)})["reason"]


def test_the_experts_own_answers_say_why_they_disagree_and_which_say_nothing():
    note = expert_answers_note(
        {
            "consensus": _answer(2.0),
            "A": _answer(1.0, mae=0.82, base=1.04),
            "D": _answer(3.0, mae=1.0, base=1.03, extrapolated=True),
            "C": _answer(2.4, beats=False, mae=1.12, base=1.10),
        }
    )
    assert "They range from 1.0 to 3.0 for this trial" in note
    assert "off by 0.82 to 1.00 points on average" in note
    assert "For expert D this trial lies outside the reference" in note
    assert "Force does not predict the score of expert C better than always guessing" in note
