"""Reference PCA: the thesis' sign convention, frozen axes and order-free construction."""

import json
import math

import numpy as np
import pytest

from forceskill.analysis.features import (
    FEATURE_NAMES,
    PARAMETER_NAMES,
    ReferenceSetError,
    ReferenceTransform,
    feature_positions,
    fit_reference_transform,
)
from forceskill.analysis.pipeline import ReferenceModel, analyse_trial, build_reference
from forceskill.reference_data import load_trials

TRIALS = load_trials()


@pytest.fixture(scope="module")
def reference():
    return build_reference(TRIALS)


def _column(reference, name):
    return np.array(reference.parameters)[:, PARAMETER_NAMES.index(name)]


def test_pca_signs_follow_the_thesis_meaning(reference):
    pcs = reference.transform.project(np.array(reference.parameters))
    assert np.corrcoef(pcs[:, 0], _column(reference, "q21"))[0, 1] > 0  # PC1: sudden drops
    assert np.corrcoef(pcs[:, 1], _column(reference, "q12"))[0, 1] > 0  # PC2: sudden rises
    assert np.corrcoef(pcs[:, 2], _column(reference, "v_U"))[0, 1] < 0  # PC3: lower v_U


def test_features_are_the_published_combinations(reference):
    params = np.array(reference.parameters)
    pc = reference.transform.project(params)
    z = reference.transform.standardise(params)
    f = reference.transform.features(params)
    named = dict(zip(FEATURE_NAMES, f.T, strict=True))
    r2 = math.sqrt(2.0)
    np.testing.assert_allclose(named["abruptness"], (pc[:, 0] + pc[:, 1]) / r2)
    np.testing.assert_allclose(named["smoothness"], -named["abruptness"])
    np.testing.assert_allclose(named["energy"], -(pc[:, 0] + pc[:, 2]) / r2)
    np.testing.assert_allclose(named["confidence"], (pc[:, 2] - pc[:, 0]) / r2)
    np.testing.assert_allclose(named["amplitude"], (z[:, 0] + z[:, 1]) / r2)
    np.testing.assert_allclose(named["consistency"], (z[:, 0] - z[:, 1]) / r2)


def test_components_are_orthonormal_and_explain_most_variance(reference):
    c = np.array(reference.transform.components)
    np.testing.assert_allclose(c @ c.T, np.eye(3), atol=1e-12)
    assert 0.5 < sum(reference.transform.explained_variance_ratio) <= 1.0


def test_trial_order_does_not_change_the_reference(reference):
    assert build_reference(TRIALS[::-1]).to_dict() == reference.to_dict()


def test_projecting_a_new_trial_never_changes_the_reference(reference):
    before = json.dumps(reference.to_dict())
    analyse_trial(TRIALS[4].profiles * 0.8, reference)
    assert json.dumps(reference.to_dict()) == before


def test_reference_round_trips_through_json(reference):
    text = json.dumps(reference.to_dict(), allow_nan=False)
    again = ReferenceModel.from_dict(json.loads(text))
    assert again == reference
    params = np.array(reference.parameters[0])
    np.testing.assert_array_equal(
        again.transform.features(params), reference.transform.features(params)
    )


def test_version_changes_with_the_reference(reference):
    params = np.array(reference.parameters)
    other = fit_reference_transform(params[1:])
    assert other.version != reference.transform.version
    assert ReferenceTransform.from_dict(other.to_dict()) == other


def test_positions_give_percentiles_and_the_surgeons_range(reference):
    features = np.array(reference.features)
    surgeons = np.array([r == "surgeon" for r in reference.roles])
    top = feature_positions(features.max(axis=0) + 1.0, features, surgeons)
    assert [p.percentile for p in top] == [100.0] * len(FEATURE_NAMES)
    assert all(p.within_surgeon_range is False for p in top)
    inside = feature_positions(features[surgeons].mean(axis=0), features, surgeons)
    for p, column in zip(inside, features[surgeons].T, strict=True):
        assert p.surgeon_min == column.min() and p.surgeon_max == column.max()
        assert p.within_surgeon_range
    nobody = feature_positions(features[0], features, np.zeros(len(features), dtype=bool))
    assert all(p.surgeon_mean is None for p in nobody)


def test_a_reference_needs_varying_parameters():
    with pytest.raises(ReferenceSetError, match="identical"):
        fit_reference_transform(np.tile(np.arange(8.0), (6, 1)))
    with pytest.raises(ReferenceSetError, match="at least"):
        fit_reference_transform(np.random.default_rng(0).random((3, 8)))
    with pytest.raises(ReferenceSetError, match="8 entries"):
        fit_reference_transform(np.random.default_rng(0).random((6, 5)))


def test_positions_say_what_higher_means_and_which_way_the_surgeons_lie():
    from forceskill.analysis.features import FEATURE_MEANINGS, feature_positions

    reference = np.tile(np.arange(6, dtype=float)[:, None], (1, 6))  # values 0..5 per feature
    reference[:, 1] = [5, 4, 3, 2, 1, 0]  # surgeons (the last two rows) low on feature 2
    reference[:, 2] = [0, 5, 1, 4, 2, 3]  # and on both sides of the median on feature 3
    surgeons = [False, False, False, False, True, True]
    positions = feature_positions([4.5, 4.0, 2.0, 0, 0, 0], reference, surgeons)
    first, second, third = positions[:3]
    assert first.meaning == FEATURE_MEANINGS["abruptness"] and first.n_surgeon_trials == 2
    assert first.surgeons_side == "higher" and first.toward_surgeons is True  # inside 4..5
    assert second.surgeons_side == "lower" and second.toward_surgeons is False  # 4 > 1
    assert third.surgeons_side is None and third.toward_surgeons is None
