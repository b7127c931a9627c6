"""Trial report figures: data in every figure, units on every axis, numbers that match."""

from __future__ import annotations

import numpy as np
import pytest
from tests.views.helpers import assert_units_on_axes, plotted

from forceskill import reference_data
from forceskill.analysis.force_model import fit_force_model, prepare_profiles, sample_profiles
from forceskill.analysis.maxwell import virtual_velocity
from forceskill.views import trial
from forceskill.views.style import FigureInputError

DT = 1 / 30


@pytest.fixture(scope="module")
def profiles() -> np.ndarray:
    return prepare_profiles(reference_data.load_trials()[1].profiles, 120)


@pytest.fixture(scope="module")
def fit(profiles):  # type: ignore[no-untyped-def]
    return fit_force_model(profiles, window=120)


def test_force_profiles_draw_each_incision_and_the_mean(profiles):
    figure = trial.force_profiles_figure(profiles * 10, DT, "newton", ["upper", "lower"] * 6)
    assert_units_on_axes(figure)
    assert figure["layout"]["yaxis"]["title"]["text"] == "force (N)"
    mean = next(t for t in figure["data"] if t["name"] == "mean")
    np.testing.assert_allclose(mean["y"], (profiles * 10).mean(axis=0))
    assert len([t for t in figure["data"] if t["name"].startswith("incision")]) == len(profiles)


def test_force_profiles_of_unequal_length_average_what_is_there():
    figure = trial.force_profiles_figure([[0.0, 1.0, 2.0], [2.0, 3.0]], DT, "normalised")
    mean = next(t for t in figure["data"] if t["name"] == "mean")
    assert mean["y"] == [1.0, 2.0, 2.0]
    assert "normalised" in figure["layout"]["yaxis"]["title"]["text"]


def test_force_profiles_refuse_unknown_units_and_empty_input(profiles):
    with pytest.raises(FigureInputError, match="unknown force unit"):
        trial.force_profiles_figure(profiles, DT, "pounds")
    with pytest.raises(FigureInputError, match="at least one profile"):
        trial.force_profiles_figure([], DT, "newton")


def test_virtual_motion_has_displacement_and_velocity(profiles):
    figure = trial.virtual_motion_figure(profiles, DT, 1.0, 0.5)
    assert_units_on_axes(figure)
    assert figure["layout"]["yaxis2"]["title"]["text"] == "velocity (a.u./s)"
    assert plotted(figure) > 0
    with pytest.raises(FigureInputError, match="equal length"):
        trial.virtual_motion_figure([[0.0, 1.0, 2.0], [1.0, 2.0]], DT, 1.0, 0.5)


def test_model_figure_mixture_is_a_density(profiles, fit):
    velocity = virtual_velocity(profiles, DT)
    figure = trial.model_figure(velocity, fit.means, fit.variances, fit.stationary)
    assert_units_on_axes(figure)
    mixture = next(t for t in figure["data"] if t["name"] == "model (mixture)")
    assert np.trapezoid(mixture["y"], mixture["x"]) == pytest.approx(1.0, abs=0.02)
    histogram = figure["data"][0]
    assert histogram["type"] == "histogram" and len(histogram["x"]) == velocity.size


def test_synthetic_envelope_reports_coverage(profiles, fit):
    synthetic = sample_profiles(fit, 20, profiles.shape[1]).force
    check = {"band_coverage": 0.69, "range_coverage": 0.8, "mean_inside": 0.99}
    figure = trial.synthetic_envelope_figure(profiles, synthetic, DT, "normalised", check)
    assert_units_on_axes(figure)
    assert "band coverage 69 %" in figure["layout"]["title"]["text"]
    names = {t["name"] for t in figure["data"]}
    assert {"observed mean", "synthetic mean", "observed min-max", "synthetic min-max"} <= names


def _positions() -> list[dict]:
    return [
        {
            "name": name,
            "value": 0.1 * k,
            "percentile": 10.0 * k,
            "surgeon_min": -1.0,
            "surgeon_max": 1.0,
            "surgeon_mean": 0.0,
            "surgeon_sd": 0.5,
            "within_surgeon_range": True,
        }
        for k, name in enumerate(trial.FEATURE_LABELS)
    ]


def test_features_place_the_trial_on_the_reference():
    reference = np.arange(18 * 6, dtype=float).reshape(18, 6) / 50
    roles = ["student"] * 15 + ["surgeon"] * 2 + ["unlabelled"]
    labels = [f"T{i}" for i in range(18)]
    figure = trial.feature_positions_figure(_positions(), reference, roles, labels)
    assert_units_on_axes(figure)
    marker = next(t for t in figure["data"] if t["name"] == "this trial (percentile)")
    assert marker["x"] == pytest.approx([0.1 * k for k in range(6)])
    assert marker["text"][3] == "P30"
    cohort = [t for t in figure["data"] if t["name"].startswith("reference")]
    assert sum(len(t["x"]) for t in cohort) == 18 * 6


def _answer(score, low, high, *, reliable=True, headline=True, p=0.01):
    return {
        "reliable": reliable,
        "headline": reliable and headline,
        "score": score if reliable else None,
        "low": low if reliable else None,
        "high": high if reliable else None,
        "constant": 1.4,
        "constant_low": 0.2,
        "constant_high": 2.8,
        "level": 0.8,
        "permutation_p_holm": p,
        "statement": None if reliable else "force does not predict expert C's scores yet",
        "outside": [],
    }


def test_a_score_only_where_the_evidence_holds_beside_the_averages_interval():
    evidence = {
        "state": "ready",
        "level": 0.8,
        "targets": {
            "A": _answer(2.0, 1.0, 3.0),
            "B": _answer(1.0, 0.2, 1.5, headline=False),
            "C": _answer(1.2, 0.0, 3.0, reliable=False, p=0.26),
        },
    }
    figure = trial.predictions_figure(evidence)
    assert_units_on_axes(figure)
    predicted, constant = figure["data"]
    assert predicted["x"] == [pytest.approx(-0.12), pytest.approx(0.88)]
    assert predicted["y"] == [2.0, 1.0]
    assert predicted["error_y"]["array"] == [1.0, 0.5]
    assert predicted["error_y"]["arrayminus"] == [1.0, pytest.approx(0.8)]
    assert predicted["marker"]["symbol"] == ["circle", "circle-open"]
    assert constant["y"] == [1.4, 1.4] and constant["error_y"]["array"] == [
        pytest.approx(1.4),
        pytest.approx(1.4),
    ]
    (note,) = figure["layout"]["annotations"]
    assert note["x"] == 2 and "does not predict" in note["text"] and "p = 0.26" in note["text"]
    assert figure["layout"]["xaxis"]["ticktext"] == ["expert A", "expert B", "expert C"]
    assert figure["layout"]["yaxis"]["range"] == [-0.15, 3.15]
    assert "80 % CV+ interval" in figure["layout"]["title"]["text"]
    with pytest.raises(FigureInputError, match="no judged targets"):
        trial.predictions_figure({"state": "ready", "level": 0.8, "targets": {}})


def test_force_profiles_mark_the_end_of_the_model_window(profiles):
    full = prepare_profiles(reference_data.load_trials()[1].profiles, None)
    figure = trial.force_profiles_figure(full, DT, "normalised", window_s=119 * DT)
    (line,) = figure["layout"]["shapes"]
    assert line["x0"] == pytest.approx(119 * DT)
    short = trial.force_profiles_figure(profiles, DT, "normalised", window_s=119 * DT)
    assert "shapes" not in short["layout"]
