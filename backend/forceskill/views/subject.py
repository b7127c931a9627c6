"""Figures of a subject's report: features and predicted scores over trials (a learning curve)
against the surgeons' range (``analysis.surgeon_range``: lowest to highest of the surgeon
trials, the range every page states), and the first and latest trial side by side."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from forceskill.analysis.features import FEATURE_NAMES
from forceskill.views import style
from forceskill.views.style import FigureInputError
from forceskill.views.trial import FEATURE_LABELS, METHOD_LABELS

TRIAL_AXIS = "trial (in the order performed)"


def _legend_entry(name: str, line: Mapping[str, Any]) -> go.Scatter:
    """A legend-only trace (shapes such as bands and lines have no legend of their own)."""
    return go.Scatter(x=[None], y=[None], mode="lines", line=dict(line), name=name)


def range_label(marks: Mapping[str, Mapping[str, Any]]) -> str:
    """The legend's name of the surgeons' range, with the trials it rests on."""
    counts = sorted({int(m["n"]) for m in marks.values()})
    if not counts:
        return "surgeons' range"
    trials = " or ".join(str(n) for n in counts)
    return f"surgeons' range (lowest to highest of {trials} surgeon trials)"


def _range_shape(mark: Mapping[str, float], panel: int) -> dict[str, Any]:
    """The surgeons' range as a band on subplot number `panel` (a plain dict: plotly's
    ``add_hrect`` re-scans the figure per call)."""
    suffix = "" if panel == 1 else str(panel)
    return {
        "xref": f"x{suffix} domain",
        "yref": f"y{suffix}",
        "x0": 0,
        "x1": 1,
        "type": "rect",
        "y0": mark["low"],
        "y1": mark["high"],
        "fillcolor": style.GREEN,
        "opacity": 0.18,
        "line": {"color": style.GREEN, "width": 1},
        "layer": "below",
    }


def learning_curve_figure(
    labels: Sequence[str],
    values: Mapping[str, Sequence[float]],
    benchmarks: Mapping[str, Mapping[str, float]],
    *,
    title: str,
    y_title: str,
    errors: Mapping[str, Sequence[float]] | None = None,
    panel_titles: Mapping[str, str] | None = None,
    y_range: Sequence[float] | None = None,
) -> dict[str, Any]:
    """One panel per quantity: its value per trial against the surgeons' range (band).

    Parameters
    ----------
    labels : (n_trials,) trial labels in the order performed
    values : name -> (n_trials,) values
    benchmarks : name -> ``SurgeonRange.to_dict()`` ({"low", "high", "n", ...}; may lack names)
    errors : name -> (n_trials,) symmetric error bars, optional
    """
    if not labels or not values:
        raise FigureInputError("a learning curve needs at least one analysed trial")
    names = list(values)
    cols = 3 if len(names) > 4 else 2
    rows = math.ceil(len(names) / cols)
    titles = [(panel_titles or {}).get(n, n) for n in names]
    fig = make_subplots(
        rows=rows,
        cols=cols,
        subplot_titles=titles,
        shared_xaxes=True,
        vertical_spacing=0.16,
        horizontal_spacing=0.08,
    )
    shapes: list[dict[str, Any]] = []
    for k, name in enumerate(names):
        row, col = k // cols + 1, k % cols + 1
        series = list(values[name])
        if len(series) != len(labels):
            raise FigureInputError(f"{name} has {len(series)} values for {len(labels)} trials")
        error = None
        if errors and name in errors:
            error = {"type": "data", "array": list(errors[name]), "thickness": 1.2, "width": 4}
        fig.add_trace(
            go.Scatter(
                x=list(labels),
                y=series,
                mode="lines+markers",
                name=name,
                error_y=error,
                customdata=list(labels),
                meta="trials",
                line={"color": style.BLUE, "width": 2.5},
                marker={"size": 9},
                showlegend=False,
                hovertemplate="%{x}: %{y:.2f}<extra>" + titles[k] + "</extra>",
            ),
            row=row,
            col=col,
        )
        mark = benchmarks.get(name)
        if mark:
            shapes.append(_range_shape(mark, k + 1))
    fig.add_trace(_legend_entry("subject", {"color": style.BLUE, "width": 2.5}))
    fig.add_trace(
        _legend_entry(range_label(benchmarks), {"color": style.rgba(style.GREEN, 0.3), "width": 10})
    )
    height = 300 * rows + 120
    legend = {"orientation": "h", "x": 0, "y": -90 / height, "yanchor": "top"}
    fig.update_layout(
        style.base_layout(title, TRIAL_AXIS, y_title)
        | {"height": height, "shapes": shapes, "legend": legend}
    )
    style.style_subplot_axes(fig, TRIAL_AXIS, y_title)
    fig.update_xaxes(type="category")
    for row in range(1, rows):  # one x title under the bottom row, one y title per row
        fig.update_xaxes(title_text="", row=row)
    for col in range(2, cols + 1):
        fig.update_yaxes(title_text="", col=col)
    if y_range is not None:
        fig.update_yaxes(range=list(y_range))
    return style.to_dict(fig)


def first_latest_profiles_figure(
    first_label: str,
    first: Sequence[Sequence[float]],
    latest_label: str,
    latest: Sequence[Sequence[float]],
    dt: float,
) -> dict[str, Any]:
    """Normalised force (mean +- SD and each incision) of the first and latest trial side by side.

    Parameters
    ----------
    first, latest : (n_incisions, n_samples) normalised profiles
    dt : float
        Sampling step (s).
    """
    fig = make_subplots(
        rows=1,
        cols=2,
        shared_yaxes=True,
        horizontal_spacing=0.06,
        subplot_titles=(f"first: {first_label}", f"latest: {latest_label}"),
    )
    for col, profiles, colour in ((1, first, style.ORANGE), (2, latest, style.BLUE)):
        data = style.as_profiles(profiles)
        x = [j * dt for j in range(data.shape[1])]
        for i, row in enumerate(data):
            fig.add_trace(
                go.Scatter(
                    x=x,
                    y=row,
                    mode="lines",
                    showlegend=False,
                    name=f"incision {i + 1}",
                    line={"color": style.rgba(colour, 0.3), "width": 1},
                ),
                row=1,
                col=col,
            )
        mean, sd = style.mean_sd(data)
        label = first_label if col == 1 else latest_label
        for trace in style.band_traces(np.asarray(x), mean, sd, colour, f"{label} mean", label):
            fig.add_trace(trace, row=1, col=col)
    y_title = style.force_title("normalised")
    fig.update_layout(style.base_layout("First and latest trial", style.TIME_TITLE, y_title))
    style.style_subplot_axes(fig, style.TIME_TITLE, y_title)
    fig.update_yaxes(title_text="", row=1, col=2)
    return style.to_dict(fig)


def first_latest_features_figure(
    first_label: str,
    first: Mapping[str, float],
    latest_label: str,
    latest: Mapping[str, float],
    benchmarks: Mapping[str, Mapping[str, float]],
) -> dict[str, Any]:
    """Each feature of the first and latest trial, joined, over the surgeons' range."""
    names = [n for n in FEATURE_NAMES if n in first and n in latest]
    if not names:
        raise FigureInputError("the first and latest trial share no features")
    labels = [FEATURE_LABELS[n] for n in names]
    fig = go.Figure()
    ranged = [n for n in names if n in benchmarks]
    for k, name in enumerate(ranged):
        mark = benchmarks[name]
        fig.add_trace(
            go.Scatter(
                x=[mark["low"], mark["high"]],
                y=[FEATURE_LABELS[name]] * 2,
                mode="lines",
                line={"color": style.rgba(style.GREEN, 0.35), "width": 14},
                name=range_label(benchmarks),
                legendgroup="surgeons",
                showlegend=k == 0,
                hoverinfo="skip",
            )
        )
    for k, name in enumerate(names):
        fig.add_trace(
            go.Scatter(
                x=[first[name], latest[name]],
                y=[labels[k]] * 2,
                mode="lines",
                line={"color": style.GREY, "width": 2},
                showlegend=False,
                hoverinfo="skip",
            )
        )
    for label, series, colour, symbol in (
        (f"first ({first_label})", first, style.ORANGE, "circle-open"),
        (f"latest ({latest_label})", latest, style.BLUE, "circle"),
    ):
        fig.add_trace(
            go.Scatter(
                x=[series[n] for n in names],
                y=labels,
                mode="markers",
                name=label,
                marker={"color": colour, "size": 13, "symbol": symbol, "line": {"width": 2.5}},
                hovertemplate="%{y}: %{x:.2f}<extra>" + label + "</extra>",
            )
        )
    layout = style.base_layout(
        "Features: first against latest trial",
        f"feature value ({style.FEATURE_UNIT})",
        "feature",
    )
    layout["yaxis"] |= {"autorange": "reversed", "categoryorder": "array", "categoryarray": labels}
    fig.update_layout(layout | {"height": 400})
    return style.to_dict(fig)


class SubjectTrialData(Protocol):
    label: str
    features: dict[str, float]
    predictions: Mapping[str, Mapping[str, Any]]
    profiles_normalised: list[list[float]]


class SubjectReportData(Protocol):
    """What :func:`subject_figures` needs (``services.reports.SubjectReport`` provides it)."""

    dt: float
    trials: Sequence[SubjectTrialData]
    feature_benchmarks: Mapping[str, Any]
    score_predictors: Mapping[str, Mapping[str, Any]]
    score_benchmarks: Mapping[str, Any]


def _predicted(trial: SubjectTrialData, target: str) -> float:
    answer = trial.predictions.get(target)
    if answer is None:
        raise FigureInputError(f"trial {trial.label} has no answer for {target}")
    return float(answer["score"])


def subject_figures(report: SubjectReportData) -> dict[str, dict[str, Any]]:
    """Every figure of the subject report, keyed by name; empty when no trial is analysed."""
    if not report.trials:
        return {}
    labels = [t.label for t in report.trials]
    features = {n: [t.features[n] for t in report.trials] for n in FEATURE_NAMES}
    marks = {n: m.to_dict() for n, m in report.feature_benchmarks.items()}
    figures = {
        "feature_curve": learning_curve_figure(
            labels,
            features,
            marks,
            title="Features over trials",
            y_title=f"feature ({style.FEATURE_UNIT})",
            panel_titles=FEATURE_LABELS,
        )
    }
    experts = sorted(report.score_predictors)
    if experts:
        scores = {e: [_predicted(t, e) for t in report.trials] for e in experts}
        errors = {e: [report.score_predictors[e]["held_out_mae"]] * len(labels) for e in experts}
        titles = {
            e: ("consensus" if e == "consensus" else f"expert {e}")
            + f" ({METHOD_LABELS.get(report.score_predictors[e]['method'], '')})"
            for e in experts
        }
        figures["score_curve"] = learning_curve_figure(
            labels,
            scores,
            {e: m.to_dict() for e, m in report.score_benchmarks.items()},
            title="Predicted expert scores over trials (error bars: held-out error)",
            y_title="predicted " + style.SCORE_TITLE,
            errors=errors,
            panel_titles=titles,
            y_range=(-0.1, 3.1),  # each expert's 0-3 scale
        )
    first, latest = report.trials[0], report.trials[-1]
    figures["first_latest_profiles"] = first_latest_profiles_figure(
        first.label,
        first.profiles_normalised,
        latest.label,
        latest.profiles_normalised,
        report.dt,
    )
    figures["first_latest_features"] = first_latest_features_figure(
        first.label, first.features, latest.label, latest.features, marks
    )
    return figures
