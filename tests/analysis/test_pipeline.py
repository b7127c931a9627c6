"""Entry points for services and the CLI: JSON-safe, honest and non-mutating."""

import json

import numpy as np
import pytest

from forceskill.analysis.experts import NEAREST
from forceskill.analysis.force_model import InvalidProfilesError
from forceskill.analysis.pipeline import (
    analyse_trial,
    build_reference,
    expert_agreement,
    profiles_from_long,
    reference_report,
)
from forceskill.reference_data import load_trials

TRIALS = load_trials()


@pytest.fixture(scope="module")
def reference():
    return build_reference(TRIALS)


@pytest.fixture(scope="module")
def report():
    return reference_report(TRIALS)


def test_analysis_of_a_trial_is_complete_and_json_safe(reference):
    analysis = analyse_trial(TRIALS[0].profiles, reference)
    data = json.loads(json.dumps(analysis.to_dict(), allow_nan=False))
    assert data["reference_version"] == reference.version
    assert set(data["features"]) == {
        "abruptness",
        "smoothness",
        "energy",
        "confidence",
        "amplitude",
        "consistency",
    }
    assert set(data["predictions"]) == {"A", "B", "C", "D", "consensus"}
    for answer in data["predictions"].values():
        assert 0 <= answer["low"] <= answer["score"] <= answer["high"] <= 3
        assert answer["loo_mae"] >= 0 and answer["baseline_mae"] > 0
    assert data["predictions"]["consensus"]["details"] == []
    for expert in "ABCD":
        details = data["predictions"][expert]["details"]
        assert {p["expert"] for p in details} == {expert} and len(details) == 6
    assert 0 <= data["predictive_check"]["band_coverage"] <= 1
    assert data["metrics"]["peak_force"] <= 1.0


def test_a_reference_trial_analysed_again_lands_on_its_reference_position(reference):
    index = reference.labels.index("SB")
    trial = next(t for t in TRIALS if t.label == "SB")
    analysis = analyse_trial(trial.profiles, reference)
    features = [analysis.coordinates[p.name] for p in analysis.positions]
    np.testing.assert_array_equal(features, reference.features[index])


def test_newtons_are_normalised_by_the_fixed_force_scale(reference):
    trial = TRIALS[2]
    normalised = analyse_trial(trial.profiles, reference)
    in_newtons = analyse_trial(trial.profiles * 7.5, reference, force_scale=7.5)
    np.testing.assert_allclose(in_newtons.fit.means, normalised.fit.means, rtol=1e-6)
    assert in_newtons.metrics.peak_force == pytest.approx(7.5 * normalised.metrics.peak_force)


def test_a_different_sampling_step_is_flagged(reference):
    analysis = analyse_trial(TRIALS[1].profiles, reference, dt=0.01)
    assert any("resample" in m for m in analysis.messages)


def test_far_away_trials_are_marked_extrapolated(reference):
    analysis = analyse_trial(TRIALS[5].profiles * 5.0, reference)
    assert any(p.extrapolated for p in analysis.predictions)
    assert analysis.outside, "the features outside the reference are named"
    named = next(m for m in analysis.messages if "outside the reference" in m)
    assert all(mark["name"] in named for mark in analysis.outside)
    assert not any(a["reliable"] for a in analysis.answers.values() if a["outside"])


def test_bad_profiles_raise_a_value_error_and_leave_the_reference_alone(reference):
    before = reference.to_dict()
    with pytest.raises(InvalidProfilesError):
        analyse_trial(TRIALS[0].profiles[:1], reference)
    assert reference.to_dict() == before


def test_reference_report_covers_every_trial_with_leave_one_out_predictions(report, reference):
    assert [row["label"] for row in report] == sorted(t.label for t in TRIALS)
    json.dumps(report, allow_nan=False)
    nearest = {
        e: next(p for p in ps if p.method == NEAREST) for e, ps in reference.predictors.items()
    }
    for row in report:
        assert 0 < row["stability"] <= 1 and row["reference_version"] == reference.version
        for prediction in row["predictor_details"]:
            if prediction["method"] != NEAREST:
                continue
            predictor = nearest[prediction["expert"]]
            if row["label"] in predictor.labels:
                i = predictor.labels.index(row["label"])
                assert prediction["value"] == predictor.loo_predictions[i]
        loo = reference.assessment.loo[row["label"]]
        assert row["predictions"] == {t: vars(i) for t, i in loo.items()}


def test_expert_agreement_uses_the_fully_rated_trials(reference):
    forms = {icc.form: icc for icc in expert_agreement(reference)}
    assert forms["ICC2"].icc == pytest.approx(0.45, abs=0.02)


def test_long_rows_become_profiles_and_bad_rows_are_refused():
    trial = TRIALS[0]
    n, m = trial.profiles.shape
    incisions = np.repeat(np.arange(1, n + 1), m)
    samples = np.tile(np.arange(m), n)
    order = np.random.default_rng(0).permutation(n * m)  # row order must not matter
    profiles = profiles_from_long(
        incisions[order].tolist(), samples[order].tolist(), trial.profiles.ravel()[order].tolist()
    )
    np.testing.assert_array_equal(profiles, trial.profiles)
    with pytest.raises(InvalidProfilesError, match="twice"):
        profiles_from_long([1, 1, 2, 2], [0, 0, 0, 1], [0.1, 0.2, 0.3, 0.4])
    with pytest.raises(InvalidProfilesError, match="gaps"):
        profiles_from_long([1, 1, 2, 2], [0, 2, 0, 1], [0.1, 0.2, 0.3, 0.4])
    with pytest.raises(InvalidProfilesError, match="unequal"):
        profiles_from_long([1, 1, 1, 2, 2], [0, 1, 2, 0, 1], [0.1, 0.2, 0.5, 0.3, 0.4])
