"""A new trial's pre-specified answer: its score is 1-NN on the whole reference, its CV+
interval rests on the very held-out predictions the evidence judged, and the constant's is
built the same way."""

from __future__ import annotations

import numpy as np
import pytest

from forceskill import reference_data
from forceskill.analysis import evidence
from forceskill.analysis.assessment import CONSENSUS, coordinate_table
from forceskill.analysis.experts import SCORE_RANGE
from forceskill.analysis.features import fit_reference_transform
from forceskill.analysis.inference import cv_plus
from forceskill.analysis.pipeline import ReferenceModel, build_reference
from forceskill.analysis.prespecified import (
    NewTrialError,
    fold_axes,
    held_out,
    new_trial_answer,
    trial_points,
)


@pytest.fixture(scope="module")
def reference() -> ReferenceModel:
    return build_reference(reference_data.load_trials())


@pytest.fixture(scope="module")
def found(reference: ReferenceModel) -> evidence.Evidence:
    parameters = np.array(reference.parameters)
    return evidence.assess(
        reference.labels, parameters, reference.scores, reference.subjects, permutations=1000
    )


def _new_trial(reference: ReferenceModel) -> np.ndarray:
    """A trial between two reference trials (not one of them)."""
    p = np.array(reference.parameters)
    return 0.6 * p[0] + 0.4 * p[7]


@pytest.mark.parametrize("target", ["A", "B", CONSENSUS])
def test_interval_rests_on_the_evidences_held_out_predictions(
    reference: ReferenceModel, found: evidence.Evidence, target: str
) -> None:
    y = evidence.score_targets(reference.scores)[target]
    axes = fold_axes(np.array(reference.parameters), found.groups)
    x = _new_trial(reference)
    answer = new_trial_answer(axes, y, x, 0.8)
    rated = np.flatnonzero(np.isfinite(y))
    mu, residuals, means, spread, sizes = [], [], [], [], {}
    for i in rated:  # by hand: the reference learnt without i's subject, as the evidence has it
        k = found.groups[i]
        keep = found.groups != k
        train = rated[keep[rated]]
        transform = fit_reference_transform(np.array(reference.parameters)[keep])
        table = coordinate_table(transform, np.vstack([np.array(reference.parameters), x]))
        points = np.column_stack([table["amplitude"], table["consistency"]])
        nearest = train[np.argmin(np.linalg.norm(points[train] - points[-1], axis=1))]
        mu.append(y[nearest])
        held_out = found.trials[reference.labels[i]][target].score
        residuals.append(abs(y[i] - held_out))
        means.append(y[train].mean())
        spread.append(abs(y[i] - y[train].mean()))
        sizes[k] = sizes.get(k, 0) + 1
    order = [sizes[k] for k in dict.fromkeys(found.groups[rated])]
    expected = cv_plus(mu, residuals, 0.8, bounds=SCORE_RANGE, fold_sizes=order)
    constant = cv_plus(means, spread, 0.8, bounds=SCORE_RANGE, fold_sizes=order)
    assert (answer.low, answer.high) == pytest.approx((expected.low, expected.high))
    assert (answer.constant_low, answer.constant_high) == pytest.approx(
        (constant.low, constant.high)
    )
    assert answer.constant == pytest.approx(np.nanmean(y))


def test_score_is_the_nearest_rated_trial_on_the_references_axes(
    reference: ReferenceModel, found: evidence.Evidence
) -> None:
    y = evidence.score_targets(reference.scores)["A"]
    x = _new_trial(reference)
    table = coordinate_table(reference.transform, np.vstack([np.array(reference.parameters), x]))
    points = np.column_stack([table["amplitude"], table["consistency"]])
    rated = np.flatnonzero(np.isfinite(y))
    nearest = rated[np.argmin(np.linalg.norm(points[rated] - points[-1], axis=1))]
    answer = new_trial_answer(fold_axes(np.array(reference.parameters), found.groups), y, x, 0.8)
    assert answer.score == y[nearest]


def test_a_non_finite_trial_is_refused(reference: ReferenceModel, found: evidence.Evidence) -> None:
    axes = fold_axes(np.array(reference.parameters), found.groups)
    y = evidence.score_targets(reference.scores)["A"]
    with pytest.raises(NewTrialError):
        new_trial_answer(axes, y, np.full(8, np.nan), 0.8)


def test_reused_held_out_errors_and_points_give_the_same_answer(
    reference: ReferenceModel, found: evidence.Evidence
) -> None:
    axes = fold_axes(np.array(reference.parameters), found.groups)
    x = _new_trial(reference)
    points = trial_points(axes, x)
    for y in evidence.score_targets(reference.scores).values():
        assert new_trial_answer(axes, y, x, 0.8, held_out(axes, y), points) == (
            new_trial_answer(axes, y, x, 0.8)
        )
