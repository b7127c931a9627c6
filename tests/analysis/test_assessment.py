"""Strict, nested leave-one-out: equivalence with a reference built without the trial,
independence of a fold from its held-out trial, the constant baseline, interval coverage."""

import json
import math

import numpy as np
import pytest

from forceskill.analysis import assessment
from forceskill.analysis.assessment import (
    CONSENSUS,
    baseline_loo,
    conformal_half_width,
    consensus_scores,
    learn,
    nested_loo,
)
from forceskill.analysis.pipeline import (
    ReferenceModel,
    build_reference,
    reference_from_parameters,
)
from forceskill.reference_data import load_trials


@pytest.fixture(scope="module")
def reference():
    return build_reference(load_trials())


def _targets(reference):
    experts = {
        e: np.array([np.nan if v is None else float(v) for v in s])
        for e, s in reference.scores.items()
    }
    return experts | {CONSENSUS: consensus_scores(experts)}


@pytest.mark.parametrize("label", ["G", "C2", "A1", "SA"])
def test_a_trials_loo_answer_is_its_answer_against_a_reference_built_without_it(reference, label):
    i = reference.labels.index(label)
    keep = [k for k in range(len(reference.labels)) if k != i]
    without = reference_from_parameters(
        [reference.labels[k] for k in keep],
        [reference.roles[k] for k in keep],
        np.array(reference.parameters)[keep],
        {e: [s[k] for k in keep] for e, s in reference.scores.items()},
        reference.fit_settings,
    )
    assert label not in without.labels
    answers = without.answers(without.coordinates(np.array(reference.parameters[i])))
    stored = reference.assessment.loo[label]
    assert set(answers) == set(stored) == {"A", "B", "C", "D", CONSENSUS}
    for target, interval in stored.items():
        got = answers[target]
        assert (got["score"], got["low"], got["high"]) == (
            interval.score,
            interval.low,
            interval.high,
        ), target


def test_a_fold_does_not_depend_on_its_held_out_trial(reference):
    parameters = np.array(reference.parameters)
    targets = _targets(reference)
    original = nested_loo(parameters, targets)
    i = reference.labels.index("H")
    changed_parameters = parameters.copy()
    changed_parameters[i] = parameters[i] * 1.7 + 0.3
    changed_targets = {t: y.copy() for t, y in targets.items()}
    changed_targets["A"][i] = 3.0 - changed_targets["A"][i]
    changed_targets[CONSENSUS][i] = 0.0
    perturbed = nested_loo(changed_parameters, changed_targets)
    before, after = original.folds[i], perturbed.folds[i]
    assert before.transform == after.transform
    assert set(before.headlines) == set(after.headlines)
    for target, headline in before.headlines.items():
        other = after.headlines[target]
        assert (headline.method, headline.space) == (other.method, other.space)
        np.testing.assert_array_equal(headline.points, other.points)
        np.testing.assert_array_equal(headline.scores, other.scores)
        assert headline.half_width == other.half_width
        assert headline.inner_mae == other.inner_mae
    # ... while the full reference, which did see the change, moved
    assert original.full.transform != perturbed.full.transform


def test_the_constant_baseline_recomputed_by_hand(reference):
    for target, scores in _targets(reference).items():
        rated = [i for i, s in enumerate(scores) if not math.isnan(s)]
        errors = []
        for i in rated:
            others = [scores[k] for k in rated if k != i]
            errors.append(abs(scores[i] - sum(others) / len(others)))
        record = reference.assessment.records[target]
        assert record.baseline_mae == pytest.approx(sum(errors) / len(errors), abs=1e-12)
        assert record.n_rated == len(rated) == 15
        loo = [reference.assessment.loo[reference.labels[i]][target].score for i in rated]
        mae = sum(abs(p - scores[i]) for p, i in zip(loo, rated, strict=True)) / len(rated)
        assert record.loo_mae == pytest.approx(mae, abs=1e-12)
        assert record.beats_baseline == (record.loo_mae < record.baseline_mae)
    np.testing.assert_allclose(
        baseline_loo(np.array([1.0, np.nan, 3.0, 2.0])), [2.5, np.nan, 1.5, 2]
    )


def test_an_expert_force_does_not_predict_gets_the_sentence_not_a_score(reference):
    records = reference.assessment.records
    failing = [t for t, r in records.items() if not r.beats_baseline]
    assert failing, "on the shipped cohort at least expert C is not beaten by force"
    answers = reference.answers(reference.coordinates(np.array(reference.parameters[0])))
    for target in failing:
        record = records[target]
        statement = answers[target]["statement"]
        assert statement.startswith("force does not predict")
        assert f"error {record.loo_mae:.2f} vs {record.baseline_mae:.2f}" in statement
        assert "always guessing the average" in statement
        assert answers[target]["reliable"] is False
    for target in set(records) - set(failing):
        assert answers[target]["statement"] is None


def test_interval_coverage_on_the_reference_is_within_sampling_error(reference):
    for target, record in reference.assessment.records.items():
        se = math.sqrt(record.level * (1 - record.level) / record.n_rated)
        assert abs(record.interval_coverage - record.level) <= 2 * se, target
        for answers in reference.assessment.loo.values():
            interval = answers[target]
            assert 0.0 <= interval.low <= interval.score <= interval.high <= 3.0


def test_interval_coverage_on_a_larger_synthetic_reference_is_near_nominal():
    rng = np.random.default_rng(3)
    n = 32
    parameters = rng.normal(size=(n, 8))
    signal = 1.5 + 0.6 * (parameters[:, 0] + parameters[:, 1]) / np.sqrt(2)
    scores = np.clip(signal + rng.normal(scale=0.35, size=n), 0, 3)
    noise = np.clip(1.5 + rng.normal(scale=0.8, size=n), 0, 3)
    result = nested_loo(parameters, {"linear": scores, "noise": noise})
    linear, pure_noise = result.records["linear"], result.records["noise"]
    se = math.sqrt(0.8 * 0.2 / n)
    assert abs(linear.interval_coverage - 0.8) <= 2 * se
    assert abs(pure_noise.interval_coverage - 0.8) <= 2 * se
    assert linear.beats_baseline and linear.loo_mae < 0.75 * linear.baseline_mae
    assert linear.spearman > 0.5
    assert pure_noise.loo_mae > 0.9 * pure_noise.baseline_mae


def test_the_conformal_half_width_is_the_right_order_statistic():
    residuals = [0.5, -0.1, 0.3, 2.0, -1.0, 0.0, 0.2, 0.4, 0.9]  # m = 9: rank ceil(0.8 * 10) = 8
    assert conformal_half_width(residuals, 0.8) == 1.0
    assert conformal_half_width([0.1, 0.2], 0.8) is None  # rank 3 > m: the whole scale


def test_learn_needs_enough_rated_trials_and_skips_the_rest():
    rng = np.random.default_rng(0)
    parameters = rng.normal(size=(8, 8))
    few = np.array([1, 2, 0] + [np.nan] * 5)
    learned = learn(parameters, {"few": few, "all": rng.uniform(0, 3, 8)})
    assert set(learned.headlines) == {"all"}


def test_features_outside_the_reference_are_named(reference):
    far = np.array(reference.parameters[0]) * 6.0
    marks = reference.outside(reference.coordinates(far))
    assert marks and all(m["side"] in ("above", "below") for m in marks)
    names = {m["name"] for m in marks}
    assert names <= {"abruptness", "smoothness", "energy", "confidence", "amplitude", "consistency"}
    inside = reference.outside(reference.coordinates(np.array(reference.parameters[0])))
    assert inside == []


def test_the_assessment_survives_json_and_the_report_has_the_agreed_shape(reference):
    data = json.loads(json.dumps(reference.to_dict(), allow_nan=False))
    again = ReferenceModel.from_dict(data)
    assert again.assessment.report() == reference.assessment.report()
    report = reference.assessment.report()
    assert set(report) == {"experts", "trials"}
    for record in report["experts"].values():
        assert set(record) == {
            "predictor",
            "loo_mae",
            "baseline_mae",
            "beats_baseline",
            "spearman",
            "interval_coverage",
        }
    assert set(report["trials"]) == set(reference.labels)
    assert set(report["trials"]["G"]["loo_predictions"]) == {"A", "B", "C", "D", CONSENSUS}
    legacy = {k: v for k, v in data.items() if k != "assessment"}
    assert ReferenceModel.from_dict(legacy).assessment.report() == report


def test_candidate_details_carry_the_strict_loo_of_the_full_reference(reference):
    for expert, predictors in reference.predictors.items():
        headline = reference.assessment.headlines[expert]
        assert len(predictors) == len(assessment.CANDIDATES)
        for predictor in predictors:
            name = assessment.candidate_name((predictor.method, predictor.space))
            assert predictor.loo_mae == pytest.approx(headline.inner_mae[name])
