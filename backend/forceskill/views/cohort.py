"""Figures of the cohort view: v_L against v_U and the PCA planes with interpolated expert-score
contours (thesis Fig. 5.13), force samples by expert score (Fig. 5.8), inter-rater agreement and
the Spearman correlations of model parameters with each expert.

Past `DENSITY_ABOVE` trials a plane draws each role as density contours instead of one labelled
marker per trial, and the score layer is the mean score per grid cell instead of an
interpolation; the title says so. The figure's size then no longer grows with the cohort.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots
from scipy.interpolate import griddata

from forceskill.views import style
from forceskill.views.style import FigureInputError
from forceskill.views.trial import FEATURE_LABELS

GRID_SIZE = 40
DENSITY_ABOVE = 2000  # trials on a plane past which it is drawn as densities
ARROW_LENGTH = 1.6  # standardised units along a feature direction
CONTOUR_MIN_POINTS = 3
LABEL_CLEARANCE = 0.05  # a label moves off a neighbour nearer than this share of the plot
SCORE_STEP = 0.5  # the score contours' spacing (points)
SCORE_LEVELS = {"start": SCORE_STEP / 2, "end": 3 - SCORE_STEP / 2, "size": SCORE_STEP}
"""Levels between the half points: a contour level equal to a score drew a stray dash on every
plateau of trials with that score (issue 22)."""
PC_TITLE = "{} (standardised units)"
VELOCITY_TITLE = "{} (virtual velocity, a.u./s)"
_R2 = 1 / math.sqrt(2)
# Feature directions drawn on each plane (thesis 6.3.1): name, d(x), d(y).
PLANE_DIRECTIONS = {
    ("pc1", "pc2"): (("Abruptness", _R2, _R2),),
    ("pc1", "pc3"): (("Energy", -_R2, -_R2), ("Confidence", -_R2, _R2)),
}


def score_surface(
    x: Sequence[float], y: Sequence[float], scores: Sequence[float], size: int = GRID_SIZE
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Linearly interpolated scores on a regular grid over the rated points (Fig. 5.13).

    Parameters
    ----------
    x, y, scores : (n_rated,) coordinates and scores of the rated trials
    size : int
        Grid points per axis.

    Returns
    -------
    (grid_x (size,), grid_y (size,), z (size, size)) or None
        ``z[i, j]`` is the score at ``(grid_x[j], grid_y[i])``, NaN outside the convex hull;
        None when fewer than three distinct, non-collinear points are rated.
    """
    points = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
    values = np.asarray(scores, dtype=float)
    if len(np.unique(points, axis=0)) < CONTOUR_MIN_POINTS:
        return None
    grid_x = np.linspace(points[:, 0].min(), points[:, 0].max(), size)
    grid_y = np.linspace(points[:, 1].min(), points[:, 1].max(), size)
    mesh_x, mesh_y = np.meshgrid(grid_x, grid_y)
    try:
        z = griddata(points, values, (mesh_x, mesh_y), method="linear")
    except Exception as exc:  # scipy raises QhullError (not a ValueError) on collinear points
        if type(exc).__name__ != "QhullError":
            raise
        return None
    return grid_x, grid_y, z


def binned_score_surface(
    x: Sequence[float], y: Sequence[float], scores: Sequence[float], size: int = GRID_SIZE
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The mean score per cell of a regular ``size`` x ``size`` grid over the rated points.

    Returns (cell centres x (size,), y (size,), z (size, size)) with ``z[i, j]`` the mean score
    at ``(x[j], y[i])``, NaN in empty cells; None when the points span no area.
    """
    xs, ys = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if xs.size < CONTOUR_MIN_POINTS or np.ptp(xs) == 0 or np.ptp(ys) == 0:
        return None
    edges = (np.linspace(xs.min(), xs.max(), size + 1), np.linspace(ys.min(), ys.max(), size + 1))
    weights = np.asarray(scores, dtype=float)
    total, _, _ = np.histogram2d(xs, ys, bins=edges, weights=weights)
    count, _, _ = np.histogram2d(xs, ys, bins=edges)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(count > 0, total / count, np.nan).T
    centres = [(e[:-1] + e[1:]) / 2 for e in edges]
    return centres[0], centres[1], z


def _trial_markers(
    fig: go.Figure, points: Sequence[Mapping[str, Any]], x: list[float], y: list[float]
) -> None:
    """One labelled marker per trial, one trace per role (the page finds them by ``meta``)."""
    positions = label_positions(x, y)
    for role in sorted({p["role"] for p in points}):
        chosen = [i for i, p in enumerate(points) if p["role"] == role]
        fig.add_trace(
            go.Scatter(
                x=[x[i] for i in chosen],
                y=[y[i] for i in chosen],
                mode="markers+text",
                text=[points[i]["label"] for i in chosen],
                textposition=[positions[i] for i in chosen],
                customdata=[points[i]["label"] for i in chosen],
                meta="trials",
                name=f"{role} ({len(chosen)})",
                marker={
                    "color": style.ROLE_COLOURS.get(role, style.GREY),
                    "size": 10,
                    "line": {"color": "white", "width": 1},
                },
                hovertemplate="%{customdata}: (%{x:.2f}, %{y:.2f})<extra>" + role + "</extra>",
            )
        )


def label_positions(x: Sequence[float], y: Sequence[float]) -> list[str]:
    """Where each marker's label goes: above it, unless a neighbour lies nearer than
    `LABEL_CLEARANCE` of the plot (axes scaled to their ranges), then on the side away from it,
    so two close trials' labels (F and C2 of the reference cohort) do not print over each
    other."""
    xy = np.column_stack([x, y]).astype(float)
    spans = np.ptp(xy, axis=0)
    xy = xy / np.where(spans > 0, spans, 1.0)
    positions = []
    for i, point in enumerate(xy):
        offsets = xy - point
        distances = np.hypot(offsets[:, 0], offsets[:, 1])
        distances[i] = np.inf
        nearest = int(np.argmin(distances))  # itself (at infinity) when it is alone
        if distances[nearest] >= LABEL_CLEARANCE:
            positions.append("top center")
            continue
        dx, dy = offsets[nearest]
        if abs(dy) >= abs(dx):
            positions.append("bottom center" if dy > 0 else "top center")
        else:
            positions.append("middle left" if dx > 0 else "middle right")
    return positions


def _edges(values: np.ndarray) -> np.ndarray:
    """`GRID_SIZE` equal bins over the values (a unit-wide one around a constant)."""
    low, high = float(values.min()), float(values.max())
    if high <= low:
        low, high = low - 0.5, high + 0.5
    return np.linspace(low, high, GRID_SIZE + 1)


def _trial_densities(fig: go.Figure, roles: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    """Each role's trials as contour lines of its trial count per grid cell, in its colour: the
    counts are binned here, so the figure's size does not grow with the cohort."""
    edges = (_edges(x), _edges(y))
    centres = [(e[:-1] + e[1:]) / 2 for e in edges]
    for role in sorted(set(roles.tolist())):
        chosen = roles == role
        counts, _, _ = np.histogram2d(x[chosen], y[chosen], bins=edges)
        colour = style.ROLE_COLOURS.get(role, style.GREY)
        fig.add_trace(
            go.Contour(
                x=centres[0],
                y=centres[1],
                z=counts.T,
                ncontours=8,
                contours={"coloring": "lines"},
                colorscale=[[0, colour], [1, colour]],
                showscale=False,
                line={"width": 1.5},
                meta="trial-density",
                name=f"{role} ({int(chosen.sum())} trials, density)",
                showlegend=True,
                hovertemplate=f"{role}: %{{z:.0f}} trials in this cell<extra></extra>",
            )
        )


def _expert_scores(points: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """Expert code -> every point's score by that expert, shape (n_points,), NaN where unrated;
    one pass over the points, so a plane costs array operations and not a loop per expert."""
    experts = sorted({e for p in points for e, s in p["scores"].items() if s is not None})
    table = np.full((len(experts), len(points)), np.nan)
    row = {e: i for i, e in enumerate(experts)}
    for j, point in enumerate(points):
        for expert, score in point["scores"].items():
            if score is not None:
                table[row[expert], j] = score
    return dict(zip(experts, table, strict=True))


def plane_figure(
    points: Sequence[Mapping[str, Any]],
    x_name: str,
    y_name: str,
    *,
    title: str,
    x_title: str,
    y_title: str,
) -> dict[str, Any]:
    """Labelled trials on one plane with each expert's interpolated score as a contour layer.

    Parameters
    ----------
    points : sequence of dicts with ``label``, ``role``, ``coordinates`` (name -> value) and
        ``scores`` (expert -> score or None)
    x_name, y_name : names of the plotted coordinates (``pc1``, ``v_L``, ...)

    The contour of the first expert is visible; the page switches experts by toggling
    ``visible`` on traces whose ``meta`` is ``{"expert": code}``. Past `DENSITY_ABOVE` points
    the trials are density contours and the scores binned means (the title says so).
    """
    if not points:
        raise FigureInputError("no trials to plot on this plane")
    x = np.array([p["coordinates"][x_name] for p in points], dtype=float)
    y = np.array([p["coordinates"][y_name] for p in points], dtype=float)
    dense = len(points) > DENSITY_ABOVE
    surface_of = binned_score_surface if dense else score_surface
    fig = go.Figure()
    shown = False
    for expert, scores in _expert_scores(points).items():
        rated = ~np.isnan(scores)
        surface = surface_of(x[rated], y[rated], scores[rated])
        if surface is None:
            continue
        grid_x, grid_y, z = surface
        fig.add_trace(
            go.Contour(
                x=grid_x,
                y=grid_y,
                z=z,
                zmin=0,
                zmax=3,
                colorscale="Cividis",
                contours=SCORE_LEVELS,
                opacity=0.75,
                visible=not shown,
                name=f"expert {expert} score",
                meta={"expert": expert},
                line={"width": 0.5},
                colorbar={"title": {"text": "score (points)"}, "len": 0.8},
                hovertemplate=f"expert {expert}: %{{z:.1f}}<extra></extra>",
            )
        )
        shown = True
    if dense:
        _trial_densities(fig, np.array([p["role"] for p in points]), x, y)
    else:
        _trial_markers(fig, points, x.tolist(), y.tolist())
    if dense:
        title += (
            f" ({len(points):,} trials, more than {DENSITY_ABOVE:,}: drawn as density contours "
            "and mean score per cell)"
        )
    annotations = [
        {
            "x": 0,  # the arrow starts at the origin; its head and label sit at (ax, ay)
            "y": 0,
            "ax": ARROW_LENGTH * dx,
            "ay": ARROW_LENGTH * dy,
            "xref": "x",
            "yref": "y",
            "axref": "x",
            "ayref": "y",
            "text": name,
            "showarrow": True,
            "arrowside": "start",
            "arrowhead": 3,
            "arrowwidth": 2,
            "arrowcolor": style.VERMILLION,
            "font": {"color": style.VERMILLION, "weight": "bold"},
        }
        for name, dx, dy in PLANE_DIRECTIONS.get((x_name, y_name), ())
    ]
    layout = style.base_layout(title, x_title, y_title)
    fig.update_layout(layout | {"annotations": annotations, "height": 520})
    return style.to_dict(fig)


def force_by_score_figure(
    force_by_score: Mapping[str, Mapping[str, Any]],
    trial_counts: Mapping[str, Mapping[str, int]],
) -> dict[str, Any]:
    """Box plots of normalised force samples grouped by each expert's score (Fig. 5.8).

    Parameters
    ----------
    force_by_score : expert -> {"by_score": score -> {"n", "mean", "q1", "median", "q3"},
        optionally "n_trials" (trials whose samples are used) of "n_rated" (rated trials)}
    trial_counts : expert -> score -> number of trials given that score
    """
    experts = sorted(e for e, v in force_by_score.items() if v.get("by_score"))
    if not experts:
        raise FigureInputError("no rated trials: force by score needs expert ratings")
    fig = make_subplots(
        rows=1,
        cols=len(experts),
        shared_yaxes=True,
        horizontal_spacing=0.03,
        subplot_titles=[f"expert {e}" for e in experts],
    )
    for col, expert in enumerate(experts, start=1):
        by_score = force_by_score[expert]["by_score"]
        for score, summary in sorted(by_score.items(), key=lambda item: float(item[0])):
            n_trials = int(trial_counts.get(expert, {}).get(score, 0))
            colour = style.SCORE_COLOURS.get(round(float(score)), style.GREY)
            fig.add_trace(
                go.Box(
                    x=[score],
                    q1=[summary["q1"]],
                    median=[summary["median"]],
                    q3=[summary["q3"]],
                    mean=[summary["mean"]],
                    lowerfence=[summary["q1"]],
                    upperfence=[summary["q3"]],
                    name=f"score {score}",
                    marker={"color": colour},
                    fillcolor=style.rgba(colour, 0.5),
                    line={"color": colour},
                    showlegend=False,
                    customdata=[[n_trials, summary["n"]]],
                    meta={"expert": expert, "n_trials": n_trials},
                    hovertemplate=(
                        f"expert {expert}, score {score}\n{n_trials} trials, "
                        f"{summary['n']} samples<extra></extra>"
                    ),
                ),
                row=1,
                col=col,
            )
    y_title = style.force_title("normalised")
    title = "Force samples by expert score (box: quartiles and median, dashed: mean)"
    sampled = [v for v in force_by_score.values() if v.get("n_trials", 0) < v.get("n_rated", 0)]
    if sampled:
        used, rated = max(v["n_trials"] for v in sampled), max(v["n_rated"] for v in sampled)
        title += f"; from {used:,} of {rated:,} rated trials, evenly spaced"
    fig.update_layout(
        style.base_layout(
            title,
            style.SCORE_TITLE,
            y_title,
        )
        | {"height": 420}
    )
    style.style_subplot_axes(fig, "score (points)", "")
    fig.update_yaxes(title_text=y_title, row=1, col=1)
    fig.update_traces(boxmean=True)
    return style.to_dict(fig)


def agreement_figure(icc: Sequence[Mapping[str, Any]], n_trials: int) -> dict[str, Any]:
    """Intraclass correlations (six Shrout-Fleiss forms) with 95 % confidence intervals."""
    if not icc:
        raise FigureInputError("no agreement to draw: it needs two experts on three trials")
    forms = [f["form"] for f in icc]
    fig = go.Figure(
        go.Scatter(
            x=[f["icc"] for f in icc],
            y=forms,
            mode="markers",
            error_x={
                "type": "data",
                "symmetric": False,
                "array": [f["ci_high"] - f["icc"] for f in icc],
                "arrayminus": [f["icc"] - f["ci_low"] for f in icc],
                "thickness": 2,
            },
            marker={"size": 12, "color": style.BLUE},
            name="ICC with 95 % CI",
            customdata=[[f["ci_low"], f["ci_high"], f["description"]] for f in icc],
            hovertemplate="%{y} (%{customdata[2]})\nICC %{x:.2f} "
            "[%{customdata[0]:.2f}, %{customdata[1]:.2f}]<extra></extra>",
        )
    )
    layout = style.base_layout(
        f"Inter-rater agreement on {n_trials} trials rated by every expert",
        "intraclass correlation (1 = perfect agreement)",
        "ICC form",
    )
    layout["xaxis"] |= {"range": [min(-0.1, min(f["ci_low"] for f in icc) - 0.05), 1.0]}
    layout["yaxis"] |= {"autorange": "reversed"}
    fig.update_layout(layout | {"height": 380})
    return style.to_dict(fig)


def _correlation_label(row: Mapping[str, Any] | None) -> str:
    """The cell text: rho with a star when significant; "n/a" where rho is undefined (a constant
    score or parameter among the rated trials)."""
    if row is None:
        return ""
    if row["rho"] is None:
        return "n/a"
    return f"{row['rho']:.2f}{'*' if row['significant'] else ''}"


def correlation_figure(correlations: Mapping[str, Sequence[Mapping[str, Any]]]) -> dict[str, Any]:
    """Spearman rho of each model parameter and feature with each expert's score; cells past the
    one-tailed critical value are starred."""
    experts = sorted(correlations)
    if not experts:
        raise FigureInputError("no correlations: each expert needs four or more rated trials")
    names = [r["name"] for r in correlations[experts[0]]]
    by_expert = {e: {r["name"]: r for r in correlations[e]} for e in experts}
    z = [[by_expert[e].get(n, {}).get("rho") for e in experts] for n in names]
    text = [[_correlation_label(by_expert[e].get(n)) for e in experts] for n in names]
    critical = sorted(
        {f"{r['critical_value']:.2f} (n = {r['n']})" for e in experts for r in correlations[e]}
    )
    fig = go.Figure(
        go.Heatmap(
            z=z,
            x=[f"expert {e}" for e in experts],
            y=[FEATURE_LABELS.get(n, n) for n in names],
            text=text,
            texttemplate="%{text}",
            zmin=-1,
            zmax=1,
            colorscale=style.DIVERGING,
            colorbar={"title": {"text": "Spearman rho (1)"}},
            hovertemplate="%{y} with %{x}: rho %{z:.2f}<extra></extra>",
        )
    )
    layout = style.base_layout(
        "Spearman correlation with expert scores (* beyond critical value "
        + ", ".join(critical)
        + ")",
        "expert rater",
        "model parameter or feature",
    )
    layout["yaxis"] |= {"autorange": "reversed"}
    fig.update_layout(layout | {"height": 520})
    return style.to_dict(fig)


def _trial_counts(points: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, int]]:
    """Expert -> score -> how many trials got that score."""
    counts: dict[str, dict[str, int]] = {}
    for point in points:
        for expert, score in point["scores"].items():
            if score is not None:
                key = f"{score:g}"
                counts.setdefault(expert, {})[key] = counts.get(expert, {}).get(key, 0) + 1
    return counts


def cohort_figures(analytics: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Every cohort figure from ``services.analytics.cohort_analytics`` output; figures whose
    data are missing (no ratings, too few experts) are left out."""
    points = [
        p | {"coordinates": p["parameters"] | p["principal_components"]}
        for p in analytics["points"]
    ]
    if not points:
        return {}
    figures = {
        "velocity_plane": plane_figure(
            points,
            "v_L",
            "v_U",
            title="Model velocities v_L against v_U",
            x_title=VELOCITY_TITLE.format("v_L"),
            y_title=VELOCITY_TITLE.format("v_U"),
        ),
        "pc12_plane": plane_figure(
            points,
            "pc1",
            "pc2",
            title="PC1 against PC2 (Abruptness)",
            x_title=PC_TITLE.format("PC1"),
            y_title=PC_TITLE.format("PC2"),
        ),
        "pc13_plane": plane_figure(
            points,
            "pc1",
            "pc3",
            title="PC1 against PC3 (Energy, Confidence)",
            x_title=PC_TITLE.format("PC1"),
            y_title=PC_TITLE.format("PC3"),
        ),
    }
    if any(v.get("by_score") for v in analytics["force_by_score"].values()):
        figures["force_by_score"] = force_by_score_figure(
            analytics["force_by_score"], _trial_counts(points)
        )
    agreement = analytics["agreement"]
    if agreement.get("icc"):
        figures["agreement"] = agreement_figure(agreement["icc"], agreement["n_trials"])
    if analytics["correlations"]:
        figures["correlations"] = correlation_figure(analytics["correlations"])
    return figures
