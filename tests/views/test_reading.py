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


def _answer(score, *, reliable=True, outside=(), p=0.01, mae=0.47, base=0.72, held_out=False):
    return {
        "reliable": reliable,
        "headline": reliable and not outside,
        "held_out": held_out,
        "score": score if reliable else None,
        "low": max(score - 0.75, 0.0) if reliable else None,
        "high": min(score + 0.75, 3.0) if reliable else None,
        "constant": 1.5,
        "constant_low": 0.25,
        "constant_high": 2.75,
        "level": 0.8,
        "interval_method": "CV+",
        "mean_width": 1.6,
        "constant_mean_width": 2.5,
        "permutation_p": p / 2,
        "permutation_p_holm": p,
        "held_out_mae": mae,
        "baseline_mae": base,
        "statement": None if reliable else "force does not predict these scores yet",
        "outside": list(outside),
    }


def _evidence(targets, state="ready", skipped=None):
    return {
        "state": state,
        "message": None if state == "ready" else "the evidence of this version is being computed",
        "job_id": None,
        "unit": "subject",
        "prespecified": {"family": "nearest_neighbour", "features": ["amplitude", "consistency"]},
        "permutations": 10000,
        "targets": targets,
        "skipped": skipped or {},
    }


def test_a_reliable_consensus_is_the_headline_with_its_interval_beside_the_averages():
    headline = prediction_headline(_evidence({"consensus": _answer(2.0), "A": _answer(1.0)}))
    assert headline["shown"] is True and headline["reason"] is None
    assert (headline["score"], headline["low"], headline["high"]) == (2.0, 1.25, 2.75)
    assert headline["sentence"] == (
        "Predicted consensus score 2.0 of 3 (80 % CV+ interval 1.2 to 2.8; always guessing the "
        "average: 0.2 to 2.8)."
    )
    basis = headline["basis"]
    assert "nearest neighbour on amplitude and consistency" in basis
    assert "each subject's trials held out" in basis
    assert "off by 0.47 points on average against 0.72" in basis
    assert "p = 0.010 after Holm's correction (10000 shuffles" in basis
    assert "1.6 points wide on average, the average's 2.5" in basis


def test_a_consensus_force_does_not_predict_is_no_headline_and_says_so_with_its_p():
    worse = prediction_headline(_evidence({"consensus": _answer(2.0, reliable=False, p=0.23)}))
    assert worse["shown"] is False and worse["sentence"] == "No predicted score is shown."
    assert worse["reason"].startswith(
        "Force does not predict the experts' consensus scores better than their average yet "
        "(p = 0.230 after Holm's correction"
    )
    assert "score" not in worse
    beyond = prediction_headline(
        _evidence({"consensus": _answer(2.0, outside=[{"name": "amplitude", "side": "above"}])})
    )
    assert beyond["shown"] is False
    assert beyond["reason"] == (
        "this trial lies outside the reference trials on amplitude (above), so its predicted "
        "score would be an extrapolation"
    )
    few = prediction_headline(_evidence({"A": _answer(1.0)}))
    assert "too few rated trials" in few["reason"]


def test_while_the_evidence_is_computed_nothing_is_headlined():
    computing = prediction_headline(_evidence({}, state="computing"))
    assert computing == {
        "shown": False,
        "sentence": "No predicted score is shown yet.",
        "reason": "the evidence of this version is being computed",
    }
    assert "being computed" in expert_answers_note(_evidence({}, state="computing"))


def test_the_experts_own_answers_say_which_force_predicts_and_which_not_with_p():
    note = expert_answers_note(
        _evidence(
            {
                "consensus": _answer(2.0),
                "B": _answer(1.0, outside=[{"name": "consistency", "side": "below"}]),
                "C": _answer(2.4, reliable=False, p=0.26, mae=0.93, base=1.13),
            },
            skipped={"D": "4 rated trials in 3 folds"},
        )
    )
    assert "Force predicts the scores of expert B better than their average" in note
    assert "For expert B this trial lies outside the reference" in note
    assert (
        "Force does not predict expert C's scores better than their average yet (p = 0.260 "
        "after Holm's correction; on the reference, off by 0.93 points against 1.13"
    ) in note
    assert "Not judged for expert D: 4 rated trials in 3 folds." in note
