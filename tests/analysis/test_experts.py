"""Rater agreement against pingouin, and score predictors with leave-one-out errors."""

import json

import numpy as np
import pandas as pd
import pingouin
import pytest

from forceskill.analysis.experts import (
    ICC_FORMS,
    INTERPOLATION,
    KNN,
    NEAREST,
    RIDGE,
    RIDGE_ALPHA,
    RatingsError,
    ScorePredictor,
    intraclass_correlations,
    smoother_weights,
    train_predictor,
)
from forceskill.reference_data import EXPERTS, load_trials

PINGOUIN_NAMES = dict(
    zip(
        ICC_FORMS,
        ["ICC(1,1)", "ICC(A,1)", "ICC(C,1)", "ICC(1,k)", "ICC(A,k)", "ICC(C,k)"],
        strict=True,
    )
)


@pytest.fixture(scope="module")
def rated():
    trials = [t for t in load_trials() if all(t.scores[e] is not None for e in EXPERTS)]
    return np.array([[t.scores[e] for e in EXPERTS] for t in trials], dtype=float)


def test_fifteen_trials_were_rated_by_all_four_experts(rated):
    assert rated.shape == (15, 4)


def test_every_icc_form_matches_pingouin(rated):
    long = pd.DataFrame(
        [(i, e, rated[i, j]) for i in range(rated.shape[0]) for j, e in enumerate(EXPERTS)],
        columns=["trial", "expert", "score"],
    )
    oracle = pingouin.intraclass_corr(long, targets="trial", raters="expert", ratings="score")
    oracle = oracle.set_index("Type")
    for icc in intraclass_correlations(rated):
        row = oracle.loc[PINGOUIN_NAMES[icc.form]]
        assert icc.icc == pytest.approx(row["ICC"], abs=1e-12)
        assert icc.f_statistic == pytest.approx(row["F"], rel=1e-12)
        assert (icc.df1, icc.df2) == (row["df1"], row["df2"])
        assert icc.p_value == pytest.approx(row["pval"], rel=1e-9, abs=1e-15)
        # pingouin rounds its intervals to two decimals
        np.testing.assert_allclose([icc.ci_low, icc.ci_high], row["CI95"], atol=0.005 + 1e-12)


def test_agreement_is_poor_as_the_thesis_reports(rated):
    icc2 = next(i for i in intraclass_correlations(rated) if i.form == "ICC2")
    assert icc2.icc == pytest.approx(0.45, abs=0.02)
    assert icc2.ci_low < icc2.icc < icc2.ci_high


def test_incomplete_or_flat_ratings_are_refused():
    with pytest.raises(RatingsError, match="missing"):
        intraclass_correlations(np.array([[1.0, np.nan], [2.0, 1.0]]))
    with pytest.raises(RatingsError):
        intraclass_correlations(np.ones((5, 3)))


def _grid():
    labels = [f"t{i}" for i in range(9)]
    coordinates = [{"amplitude": float(i % 3), "consistency": float(i // 3)} for i in range(9)]
    scores = [float(i % 3) for i in range(9)]  # score = amplitude
    return labels, coordinates, scores


def test_leave_one_out_of_nearest_neighbour_is_computed_honestly():
    labels, coordinates, scores = _grid()
    predictor = train_predictor(
        "A", NEAREST, ("amplitude", "consistency"), labels, coordinates, scores
    )
    points = np.array([[c["amplitude"], c["consistency"]] for c in coordinates])
    for i, loo in enumerate(predictor.loo_predictions):
        others = [j for j in range(9) if j != i]
        distance = np.linalg.norm(points[others] - points[i], axis=1)
        assert loo == scores[others[int(np.argmin(distance))]]
    assert predictor.loo_mae == pytest.approx(
        np.mean(np.abs(np.array(predictor.loo_predictions) - scores))
    )


def test_interpolation_is_exact_inside_and_flags_extrapolation_outside():
    labels, coordinates, scores = _grid()
    predictor = train_predictor(
        "A", INTERPOLATION, ("amplitude", "consistency"), labels, coordinates, scores
    )
    inside = predictor.predict({"amplitude": 1.5, "consistency": 0.7})
    assert inside.value == pytest.approx(1.5) and not inside.extrapolated
    outside = predictor.predict({"amplitude": 9.0, "consistency": 0.5})
    assert outside.extrapolated and outside.value == 2.0
    assert outside.loo_mae == predictor.loo_mae


def test_every_predictor_is_a_linear_smoother_and_ridge_matches_its_closed_form():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(15, 5))
    y = np.clip(1.5 + 0.5 * x[:, 3] + rng.normal(scale=0.1, size=15), 0, 3)
    query = rng.normal(size=5) * 0.3
    centre = x.mean(axis=0)
    xc = x - centre
    coef = np.linalg.solve(xc.T @ xc + RIDGE_ALPHA * np.eye(5), xc.T @ (y - y.mean()))
    weights, _ = smoother_weights(RIDGE, x, query)
    assert weights @ y == pytest.approx(y.mean() + (query - centre) @ coef, abs=1e-12)
    for method in (NEAREST, KNN):
        weights, _ = smoother_weights(method, x[:, :2], query[:2])
        assert weights.sum() == pytest.approx(1.0) and np.all(weights >= 0)


def test_strict_leave_one_out_values_given_by_the_caller_are_recorded():
    labels, coordinates, scores = _grid()
    strict = [1.0] * 9
    predictor = train_predictor(
        "B", KNN, ("amplitude", "consistency"), labels, coordinates, scores, 0.5, strict
    )
    assert predictor.loo_predictions == tuple(strict)
    assert predictor.loo_mae == pytest.approx(np.mean(np.abs(np.array(scores) - 1.0)))
    assert predictor.improvement_over_nearest == pytest.approx(0.5 - predictor.loo_mae)
    json.dumps(predictor.to_dict(), allow_nan=False)
    assert ScorePredictor.from_dict(predictor.to_dict()) == predictor


def test_interpolation_agrees_with_scipy_linear_nd_interpolator():
    from scipy.interpolate import LinearNDInterpolator

    rng = np.random.default_rng(0)
    points, values = rng.random((15, 2)), rng.random(15)
    oracle = LinearNDInterpolator(points, values)
    labels = [f"t{i}" for i in range(15)]
    coordinates = [{"pc1": float(a), "pc3": float(b)} for a, b in points]
    predictor = train_predictor("C", INTERPOLATION, ("pc1", "pc3"), labels, coordinates, values)
    for query in rng.random((100, 2)) * 1.4 - 0.2:
        expected = oracle(query[None, :])[0]
        got = predictor.predict({"pc1": query[0], "pc3": query[1]})
        assert got.extrapolated == bool(np.isnan(expected))
        if not got.extrapolated:
            assert got.value == pytest.approx(expected, abs=1e-9)
