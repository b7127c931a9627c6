"""Cohort figures: interpolated score surfaces, labelled planes, force by score, agreement and
correlations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from tests.views.helpers import assert_units_on_axes, plotted

from forceskill.views import cohort
from forceskill.views.style import FigureInputError


def test_score_surface_reproduces_a_linear_score_inside_the_hull():
    x, y = [0.0, 1.0, 0.0, 1.0, 0.5], [0.0, 0.0, 1.0, 1.0, 0.5]
    scores = [a + 2 * b for a, b in zip(x, y, strict=True)]
    grid_x, grid_y, z = cohort.score_surface(x, y, scores, size=11)
    expected = grid_x[None, :] + 2 * grid_y[:, None]
    np.testing.assert_allclose(z, expected, atol=1e-12)


def test_score_surface_is_blank_outside_the_hull_and_none_when_degenerate():
    _, _, z = cohort.score_surface([0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 2.0, 3.0], size=5)
    assert math.isnan(z[-1, -1]) and z[0, 0] == pytest.approx(1.0)
    assert cohort.score_surface([0.0, 1.0], [0.0, 1.0], [1.0, 2.0]) is None
    assert cohort.score_surface([0.0, 1.0, 2.0], [0.0, 1.0, 2.0], [1.0, 2.0, 3.0]) is None


def _points() -> list[dict]:
    rng = np.random.default_rng(0)
    points = []
    for i in range(8):
        role = "surgeon" if i >= 6 else "student"
        scores = {"A": float(i % 4), "B": float((i + 1) % 3)} if role == "student" else {}
        points.append(
            {
                "label": f"P{i}",
                "role": role,
                "scores": scores,
                "parameters": {"v_L": rng.normal(), "v_U": rng.normal()},
                "principal_components": {f"pc{j}": rng.normal() for j in (1, 2, 3)},
            }
        )
    return points


def test_plane_labels_every_trial_and_shows_one_expert_at_a_time():
    points = [p | {"coordinates": p["principal_components"]} for p in _points()]
    figure = cohort.plane_figure(
        points, "pc1", "pc2", title="t", x_title="PC1 (sd)", y_title="PC2 (sd)"
    )
    labels = [c for t in figure["data"] if t.get("meta") == "trials" for c in t["customdata"]]
    assert sorted(labels) == [f"P{i}" for i in range(8)]
    contours = [t for t in figure["data"] if t["type"] == "contour"]
    assert [(t["meta"]["expert"], t["visible"]) for t in contours] == [("A", True), ("B", False)]
    arrow = figure["layout"]["annotations"][0]
    assert (arrow["text"], arrow["font"]["weight"]) == ("Abruptness", "bold")  # no markup
    with pytest.raises(FigureInputError):
        cohort.plane_figure([], "pc1", "pc2", title="t", x_title="x (1)", y_title="y (1)")


def _analytics() -> dict:
    summary = {"n": 240, "mean": 0.3, "q1": 0.2, "median": 0.3, "q3": 0.4}
    rows = [
        {
            "name": "v_L",
            "rho": 0.7,
            "p_value": 0.01,
            "n": 6,
            "critical_value": 0.83,
            "significant": False,
        },
        {
            "name": "q21",
            "rho": -0.9,
            "p_value": 0.001,
            "n": 6,
            "critical_value": 0.83,
            "significant": True,
        },
    ]
    icc = [{"form": "ICC2", "description": "two-way", "icc": 0.44, "ci_low": 0.18, "ci_high": 0.71}]
    return {
        "points": _points(),
        "force_by_score": {
            "A": {"by_score": {"0": summary, "1": summary, "2": summary, "3": summary}},
            "B": {"by_score": {"0": summary, "1": summary, "2": summary}},
        },
        "agreement": {"icc": icc, "n_trials": 6, "message": None},
        "correlations": {"A": rows, "B": rows},
    }


def test_cohort_figures_have_data_and_units():
    figures = cohort.cohort_figures(_analytics())
    assert set(figures) == {
        "velocity_plane",
        "pc12_plane",
        "pc13_plane",
        "force_by_score",
        "agreement",
        "correlations",
    }
    for name, figure in figures.items():
        assert plotted(figure) > 0, name
        assert_units_on_axes(figure)


def test_force_by_score_counts_trials_per_score():
    figure = cohort.cohort_figures(_analytics())["force_by_score"]
    counts = {}
    for trace in figure["data"]:
        expert = trace["meta"]["expert"]
        counts[expert] = counts.get(expert, 0) + trace["meta"]["n_trials"]
    assert counts == {"A": 6, "B": 6}


def test_correlations_star_significant_cells_and_name_the_critical_value():
    figure = cohort.cohort_figures(_analytics())["correlations"]
    (heatmap,) = figure["data"]
    assert heatmap["text"] == [["0.70", "0.70"], ["-0.90*", "-0.90*"]]
    assert "0.83 (n = 6)" in figure["layout"]["title"]["text"]


def test_an_undefined_correlation_is_shown_as_not_available_not_a_crash():
    """A parameter or score constant over the rated trials has no rho (a small cohort of four
    reference trials made GET /figures/cohort a 500)."""
    analytics = _analytics()
    constant = dict(analytics["correlations"]["A"][0], rho=None, significant=False)
    analytics["correlations"] = {"A": [constant, analytics["correlations"]["A"][1]]}
    (heatmap,) = cohort.cohort_figures(analytics)["correlations"]["data"]
    assert heatmap["text"] == [["n/a"], ["-0.90*"]]
    assert heatmap["z"][0] == [None]


def test_missing_ratings_leave_out_rating_figures():
    analytics = _analytics() | {
        "force_by_score": {},
        "agreement": {"icc": [], "n_trials": 0},
        "correlations": {},
    }
    for point in analytics["points"]:
        point["scores"] = {}
    assert set(cohort.cohort_figures(analytics)) == {"velocity_plane", "pc12_plane", "pc13_plane"}
    assert cohort.cohort_figures(analytics | {"points": []}) == {}


def test_labels_of_close_trials_go_to_opposite_sides():
    """F and C2 of the reference cohort (0.24, 0.49) and (0.245, 0.465) printed over each
    other when every label sat above its marker."""
    points = [
        {"label": label, "role": "student", "scores": {}, "coordinates": {"v_L": vl, "v_U": vu}}
        for label, vl, vu in (
            ("F", 0.24, 0.49),
            ("C2", 0.245, 0.465),
            ("G", -0.54, 1.58),
            ("I", 0.84, 1.45),
        )
    ]
    figure = cohort.plane_figure(points, "v_L", "v_U", title="t", x_title="x (1)", y_title="y (1)")
    trace = next(t for t in figure["data"] if t.get("meta") == "trials")
    where = dict(zip(trace["customdata"], trace["textposition"], strict=True))
    assert where == {"F": "top center", "C2": "bottom center", "G": "top center", "I": "top center"}


def test_no_score_contour_level_equals_a_score():
    """A level equal to a score drew a stray dash on the plateau between trials of that score."""
    points = [p | {"coordinates": p["principal_components"]} for p in _points()]
    figure = cohort.plane_figure(points, "pc1", "pc2", title="t", x_title="x (1)", y_title="y (1)")
    scores = {s for p in points for s in p["scores"].values()} | {0.5 * k for k in range(7)}
    for trace in (t for t in figure["data"] if t["type"] == "contour"):
        levels = trace["contours"]
        steps = round((levels["end"] - levels["start"]) / levels["size"])
        values = {levels["start"] + k * levels["size"] for k in range(steps + 1)}
        assert values and not any(math.isclose(v, s) for v in values for s in scores)
