"""The evidence of a reference: shuffled scores are seldom called reliable, a held-out answer is
the answer of a reference learnt without the trial's subject, CV+ intervals are those of the
inner references, the weights never read a score, and references keep their subjects."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from forceskill import reference_data
from forceskill.analysis import evidence
from forceskill.analysis.assessment import CONSENSUS, nested_loo
from forceskill.analysis.evidence import (
    ALPHA,
    PRESPECIFIED,
    EvidenceError,
    assess,
    evaluate,
    not_reliable_sentence,
    prepare,
    score_targets,
)
from forceskill.analysis.experts import SCORE_RANGE
from forceskill.analysis.features import FEATURE_NAMES, fit_reference_transform
from forceskill.analysis.inference import cv_plus
from forceskill.analysis.pipeline import ReferenceModel, build_reference

TARGETS = {"A", "B", "C", "D", CONSENSUS}


@pytest.fixture(scope="module")
def reference() -> ReferenceModel:
    return build_reference(reference_data.load_trials())


@pytest.fixture(scope="module")
def parameters(reference: ReferenceModel) -> np.ndarray:
    return np.array(reference.parameters)


@pytest.fixture(scope="module")
def found(reference: ReferenceModel, parameters: np.ndarray) -> evidence.Evidence:
    return assess(reference.labels, parameters, reference.scores, reference.subjects)


def _shuffled(scores: dict, order: np.ndarray, rated: np.ndarray) -> dict:
    """The rating table with its rated rows moved to ``order``'s positions (all experts
    together, so their agreement stays; the consensus is recomputed from them)."""
    table = {e: list(s) for e, s in scores.items()}
    for e, column in scores.items():
        for destination, source in zip(rated, order, strict=True):
            table[e][destination] = column[source]
    return table


@pytest.mark.parametrize("unit", ["subject", "trial"])
def test_shuffled_scores_are_called_reliable_in_at_most_5_of_100_seeded_shuffles(
    reference: ReferenceModel, parameters: np.ndarray, unit: str
) -> None:
    # The weights depend on parameters, folds and which trials are rated, not on scores
    # (prepare reads no score: test_the_weights_do_not_read_a_score), so evaluating the
    # prepared design on shuffled scores runs the whole procedure on them.
    prepared = prepare(parameters, score_targets(reference.scores), reference.subjects, unit)
    rated = np.flatnonzero([v is not None for v in reference.scores["A"]])
    flagged = 0
    for run in range(100):
        order = np.random.default_rng(1000 + run).permutation(rated)
        targets = score_targets(_shuffled(reference.scores, order, rated))
        result = evaluate(prepared, reference.labels, targets, permutations=200, seed=run)
        assert set(result.targets) == TARGETS
        flagged += any(r.reliable for r in result.targets.values())
    assert flagged <= 5  # any of the five targets: the family-wise rate Holm bounds by 5 %


def test_a_score_made_from_the_features_is_called_reliable(
    reference: ReferenceModel, parameters: np.ndarray
) -> None:
    """The check above could pass by never flagging anything; a real signal is flagged."""
    features = np.array(reference.features)
    amplitude, consistency = (features[:, FEATURE_NAMES.index(n)] for n in PRESPECIFIED.features)
    made = np.clip(np.round(1.5 + 0.9 * amplitude + 0.9 * consistency), *SCORE_RANGE)
    rated = [v is not None for v in reference.scores["A"]]
    scores = {"A": [float(v) if r else None for v, r in zip(made, rated, strict=True)]}
    result = assess(reference.labels, parameters, scores, reference.subjects, permutations=2000)
    record = result.targets["A"]
    assert record.held_out_mae < record.baseline_mae
    assert record.permutation_p_holm < ALPHA and record.reliable and record.statement is None


def _without(parameters: np.ndarray, out: np.ndarray, rated: np.ndarray, y: np.ndarray, at: int):
    """1-NN on (Amplitude, Consistency) by a reference learnt without the ``out`` trials,
    written out here from the thesis' rule rather than through the module's weights."""
    keep = ~out
    features = fit_reference_transform(parameters[keep]).features(parameters)
    space = features[:, [FEATURE_NAMES.index(n) for n in PRESPECIFIED.features]]
    train = np.flatnonzero(keep & rated)
    distance = np.sqrt(((space[train] - space[at]) ** 2).sum(axis=1))
    return float(y[train[np.argmin(distance)]])


@pytest.mark.parametrize("twins", [False, True])
def test_a_held_out_answer_is_the_answer_of_a_reference_learnt_without_its_subject(
    reference: ReferenceModel, parameters: np.ndarray, found: evidence.Evidence, twins: bool
) -> None:
    """On the shipped cohort, and with A2 cut exactly like A1 (A2 is then A1's nearest
    neighbour: leaving one trial out would predict A1 from A2)."""
    subjects = np.array(reference.subjects)
    p = parameters.copy()
    if twins:
        p[reference.labels.index("A2")] = p[reference.labels.index("A1")] * 1.0001
        found = assess(reference.labels, p, reference.scores, reference.subjects, permutations=10)
    targets = score_targets(reference.scores)
    assert found.unit == "subject" and set(found.targets) == TARGETS
    for i, label in enumerate(reference.labels):
        out = subjects == subjects[i]
        for target, y in targets.items():
            rated = np.isfinite(y)
            expected = _without(p, out, rated, y, i)
            assert found.trials[label][target].score == expected, (label, target)
    assert sum(subjects == "A") == 2  # A1 and A2 left out together


@pytest.mark.parametrize("label", ["A1", "G", "SA"])
def test_a_trials_interval_is_the_cv_plus_of_the_references_without_its_subject(
    reference: ReferenceModel, parameters: np.ndarray, found: evidence.Evidence, label: str
) -> None:
    subjects = np.array(reference.subjects)
    y = score_targets(reference.scores)["B"]
    rated = np.isfinite(y)
    a = reference.labels.index(label)
    others = [i for i in np.flatnonzero(rated) if subjects[i] != subjects[a]]
    predictions, residuals = [], []
    for i in others:
        out = (subjects == subjects[a]) | (subjects == subjects[i])
        predictions.append(_without(parameters, out, rated, y, a))
        residuals.append(abs(y[i] - _without(parameters, out, rated, y, i)))
    sizes = list(Counter(subjects[others].tolist()).values())
    expected = cv_plus(predictions, residuals, 0.8, bounds=SCORE_RANGE, fold_sizes=sizes)
    got = found.trials[label]["B"]
    assert (got.low, got.high) == (expected.low, expected.high)
    assert got.guaranteed is None  # subjects of one and two rated trials: unequal folds


def test_the_weights_do_not_read_a_score(reference: ReferenceModel, parameters: np.ndarray):
    targets = score_targets(reference.scores)
    other = {t: np.where(np.isfinite(y), 3.0 - y, np.nan) for t, y in targets.items()}
    first = prepare(parameters, targets, reference.subjects)
    second = prepare(parameters, other, reference.subjects)
    for target in TARGETS:
        a, b = first.designs[target], second.designs[target]
        assert np.array_equal(a.outer, b.outer) and np.array_equal(a.pair, b.pair)
    moved = dict(targets)
    moved["A"] = np.roll(targets["A"], 1)  # rated on other trials than prepared
    with pytest.raises(EvidenceError, match="rated on other trials"):
        evaluate(first, reference.labels, moved)


def test_trial_level_selection_is_the_nested_leave_one_out_of_the_assessment(
    reference: ReferenceModel, parameters: np.ndarray
) -> None:
    """Per-fold selection, redone by linear algebra, gives the assessment's own record."""
    result = assess(
        reference.labels, parameters, reference.scores, None, unit="trial", permutations=10
    )
    records = nested_loo(parameters, score_targets(reference.scores)).records
    for target, record in records.items():
        selection = result.targets[target].exploratory["selection"]
        assert selection["held_out_mae"] == pytest.approx(record.loo_mae, abs=1e-12)
        assert result.targets[target].baseline_mae == pytest.approx(record.baseline_mae)
        assert sum(selection["selected"].values()) == record.n_rated


def test_the_verdict_follows_the_corrected_p_and_the_report_says_how(
    found: evidence.Evidence,
) -> None:
    report = found.to_dict()
    assert report["prespecified"] == PRESPECIFIED.to_dict()
    assert report["permutations"] == evidence.DEFAULT_PERMUTATIONS >= 1000
    assert report["folds"] == 15 and report["unit"] == "subject"
    p = [found.targets[t].permutation_p for t in found.targets]
    for record in found.targets.values():
        assert record.permutation_p <= record.permutation_p_holm <= 1
        assert record.permutation_p_holm <= len(p) * record.permutation_p + 1e-12
        beats = record.held_out_mae < record.baseline_mae
        assert record.reliable == (record.permutation_p_holm < ALPHA and beats)
        expected = None if record.reliable else not_reliable_sentence(record.target)
        assert record.statement == expected
        interval = record.interval
        assert interval["method"] == "CV+" and interval["level"] == 0.8
        assert 0 < interval["mean_width"] <= interval["constant_mean_width"] <= 3
        assert 0 <= interval["coverage"] <= 1 and interval["guarantee"] is None
        names = [c["predictor"] for c in record.exploratory["candidates"]]
        assert PRESPECIFIED.name in names and len(names) == 6
    assert not_reliable_sentence("A") == (
        "force does not predict expert A's scores better than their average yet"
    )


def test_jackknife_plus_carries_its_guarantee_at_trial_level(
    reference: ReferenceModel, parameters: np.ndarray
) -> None:
    result = assess(reference.labels, parameters, reference.scores, None, unit="trial")
    for record in result.targets.values():
        assert record.interval["method"] == "jackknife+"
        assert record.interval["guarantee"] == pytest.approx(0.6)


def test_bad_inputs_are_refused_with_the_reason(reference: ReferenceModel, parameters):
    targets = score_targets(reference.scores)
    with pytest.raises(EvidenceError, match="keeps no subjects"):
        prepare(parameters, targets, None, "subject")
    with pytest.raises(EvidenceError, match="must be one of subject, trial"):
        prepare(parameters, targets, reference.subjects, "cohort")
    with pytest.raises(EvidenceError, match="at most 200 trials"):
        prepare(np.ones((201, 8)), {}, None, "trial")
    with pytest.raises(EvidenceError, match="permutations must be"):
        evaluate(prepare(parameters, {}, None, "trial"), reference.labels, {}, permutations=0)
    few = {"A": [1.0, 2.0, 3.0] + [None] * (len(parameters) - 3)}
    skipped = prepare(parameters, score_targets(few), reference.subjects)
    assert not skipped.designs and "needs at least 4" in skipped.skipped["A"]


def test_a_reference_keeps_its_subjects_without_changing_its_version(
    reference: ReferenceModel,
) -> None:
    by_label = {t.label: t.subject for t in reference_data.load_trials()}
    assert reference.subjects == tuple(by_label[label] for label in reference.labels)
    stored = reference.to_dict()
    assert ReferenceModel.from_dict(stored).subjects == reference.subjects
    older = {k: v for k, v in stored.items() if k != "subjects"}
    loaded = ReferenceModel.from_dict(older)
    assert loaded.subjects is None and loaded.version == reference.version
    assert "subjects" not in loaded.to_dict()
    anonymous = [(t.label, t.role, t.profiles, t.scores) for t in reference_data.load_trials()]
    assert build_reference(anonymous).version == reference.version
