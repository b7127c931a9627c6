"""Figures of progression: the CUSUM charts with their limits and signals, the fitted learning
curve with its plateau and interval, the outcome strip with the schedule in force, and the
cohort's trials-to-proficiency. Plain data in (the progression services' dicts), figures out."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import plotly.graph_objects as go
from plotly.subplots import make_subplots

from forceskill.views import style

JUDGED_AXIS = "judged practice trial (number)"
TRIAL_AXIS = "trial (in the order performed)"
CUSUM_AXIS = "CUSUM score (log-likelihood ratio)"
SCORE_AXIS = "predicted consensus score (points, 0-3)"
SCORE_TITLE = "score (points, 0-3)"
SCHEDULE_ROWS = ("continuous", "bandwidth", "faded", "summary", "none")


def _signal_trace(chart: Mapping[str, Any], colour: str, name: str) -> go.Scatter:
    """A marker at the chart's first signal (an empty trace when it never signalled)."""
    signal = chart.get("signal")
    x, y = ([signal["number"]], [chart["score"][signal["number"] - 1]]) if signal else ([], [])
    return go.Scatter(
        x=x,
        y=y,
        mode="markers",
        marker={"symbol": "star", "size": 16, "color": colour, "line": {"color": "#fff"}},
        name=f"{name}: signal at trial {signal['label']}" if signal else f"{name}: no signal",
        hovertemplate="signal at %{x}<extra></extra>",
    )


def cusum_figure(charts: Sequence[tuple[str, Mapping[str, Any], str]]) -> dict[str, Any]:
    """One panel per chart (title, chart dict {score, limit, signal}, colour): the score per
    judged trial, the limit h dashed, the first signal starred."""
    if not charts:
        raise style.FigureInputError("a CUSUM figure needs at least one chart")
    fig = make_subplots(
        rows=len(charts), cols=1, shared_xaxes=True, subplot_titles=[c[0] for c in charts]
    )
    for row, (title, chart, colour) in enumerate(charts, start=1):
        n = len(chart["score"])
        x = list(range(1, n + 1))
        fig.add_trace(
            go.Scatter(
                x=x, y=chart["score"], mode="lines+markers", name=title, line={"color": colour}
            ),
            row=row,
            col=1,
        )
        fig.add_trace(
            go.Scatter(
                x=[0.5, n + 0.5],
                y=[chart["limit"]] * 2,
                mode="lines",
                line={"color": style.INK, "dash": "dash", "width": 1},
                name=f"{title}: limit h = {chart['limit']:.2f}",
            ),
            row=row,
            col=1,
        )
        fig.add_trace(_signal_trace(chart, colour, title), row=row, col=1)
    height = 260 * len(charts) + 140
    fig.update_layout(
        style.base_layout("Sequential tests", JUDGED_AXIS, CUSUM_AXIS)
        | {"height": height, "legend": {"orientation": "h", "x": 0, "y": -100 / height}}
    )
    style.style_subplot_axes(fig, JUDGED_AXIS, CUSUM_AXIS)
    fig.update_xaxes(dtick=1)
    for row in range(1, len(charts)):
        fig.update_xaxes(title_text="", row=row)
    return style.to_dict(fig)


def gaussian_figure(chart: Mapping[str, Any]) -> dict[str, Any]:
    """The Gaussian CUSUM of a drop in the predicted score, with its limit and signal."""
    fig = go.Figure()
    n = len(chart["score"])
    fig.add_trace(
        go.Scatter(
            x=list(range(1, n + 1)),
            y=chart["score"],
            mode="lines+markers",
            name="Gaussian CUSUM (drop in score)",
            line={"color": style.PURPLE},
        )
    )
    fig.add_trace(
        go.Scatter(
            x=[0.5, n + 0.5],
            y=[chart["limit"]] * 2,
            mode="lines",
            line={"color": style.INK, "dash": "dash", "width": 1},
            name=f"limit h = {chart['limit']:.2f}",
        )
    )
    fig.add_trace(_signal_trace(chart, style.PURPLE, "Gaussian CUSUM"))
    fig.update_layout(
        style.base_layout("Gaussian CUSUM", JUDGED_AXIS, "CUSUM score (standard deviations)")
    )
    fig.update_xaxes(dtick=1)
    return style.to_dict(fig)


def curve_figure(
    scores: Sequence[float],
    curve: Mapping[str, Any],
    *,
    threshold: float | None,
    experts: Mapping[str, Any] | None,
) -> dict[str, Any]:
    """The predicted scores, the fitted curve, its plateau with the 95 % interval shaded, the
    criterion's threshold and the site's experts' mean level."""
    if not scores:
        raise style.FigureInputError("a learning curve needs at least one score")
    n = len(scores)
    x = list(range(1, n + 1))
    ends = [0.5, n + 0.5]
    fig = go.Figure()
    if curve.get("fitted"):
        low, high = curve["plateau_interval"]
        fig.add_trace(
            go.Scatter(
                x=ends + ends[::-1],
                y=[low, low, high, high],
                fill="toself",
                fillcolor=style.rgba(style.BLUE, 0.12),
                line={"width": 0},
                name="plateau, 95 % interval",
                hoverinfo="skip",
            )
        )
        fig.add_trace(
            go.Scatter(
                x=ends,
                y=[curve["plateau"]] * 2,
                mode="lines",
                line={"color": style.BLUE, "dash": "dot"},
                name=f"plateau {curve['plateau']:.2f}",
            )
        )
        fig.add_trace(
            go.Scatter(
                x=x,
                y=curve["curve"],
                mode="lines",
                line={"color": style.BLUE},
                name=f"fitted {curve['family']} curve",
            )
        )
    fig.add_trace(
        go.Scatter(
            x=x, y=list(scores), mode="markers", marker={"color": style.INK}, name="predicted score"
        )
    )
    if threshold is not None:
        fig.add_trace(
            go.Scatter(
                x=ends,
                y=[threshold] * 2,
                mode="lines",
                line={"color": style.VERMILLION, "dash": "dash"},
                name=f"criterion {threshold:.2f}",
            )
        )
    if experts is not None:
        fig.add_trace(
            go.Scatter(
                x=ends,
                y=[experts["mean_score"]] * 2,
                mode="lines",
                line={"color": style.GREEN},
                name=f"experts' mean ({experts['n']} surgeon trials)",
            )
        )
    fig.update_layout(style.base_layout("Learning curve", JUDGED_AXIS, SCORE_AXIS))
    fig.update_xaxes(dtick=1)
    fig.update_yaxes(range=[-0.1, 3.1])
    return style.to_dict(fig)


def outcome_strip_figure(trials: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Every trial in order: its outcome (success, failure, not judged, retention test) above
    and the feedback schedule it was recorded under below."""
    if not trials:
        raise style.FigureInputError("an outcome strip needs at least one trial")
    labels = [t["label"] for t in trials]
    fig = make_subplots(
        rows=2,
        cols=1,
        shared_xaxes=True,
        row_heights=[0.5, 0.5],
        subplot_titles=["Outcome", "Feedback schedule in force"],
    )
    kinds = {
        "success": ("circle", style.GREEN),
        "failure": ("x", style.VERMILLION),
        "not judged": ("circle-open", style.GREY),
    }
    for name, (symbol, colour) in kinds.items():
        picked = [t for t in trials if _outcome_kind(t) == name]
        fig.add_trace(
            go.Scatter(
                x=[t["label"] for t in picked],
                y=["retention test" if t["retention_test"] else "practice" for t in picked],
                mode="markers",
                marker={"symbol": symbol, "size": 13, "color": colour},
                name=name,
            ),
            row=1,
            col=1,
        )
    fig.add_trace(
        go.Scatter(
            x=labels,
            y=[t["schedule"] for t in trials],
            mode="markers",
            marker={"symbol": "square", "size": 11, "color": style.SKY},
            name="schedule",
        ),
        row=2,
        col=1,
    )
    fig.update_layout(style.base_layout("Outcomes", TRIAL_AXIS, "") | {"height": 420})
    style.style_subplot_axes(fig, TRIAL_AXIS, "")
    fig.update_xaxes(type="category", categoryorder="array", categoryarray=labels)
    fig.update_xaxes(title_text="", row=1)
    fig.update_yaxes(
        title_text="trial kind",
        type="category",
        row=1,
        categoryorder="array",
        categoryarray=["practice", "retention test"],
    )
    fig.update_yaxes(
        title_text="schedule",
        type="category",
        row=2,
        categoryorder="array",
        categoryarray=list(SCHEDULE_ROWS),
    )
    return style.to_dict(fig)


def _outcome_kind(trial: Mapping[str, Any]) -> str:
    outcome = trial.get("outcome")
    if outcome is None:
        return "not judged"
    return "success" if outcome["success"] else "failure"


def trials_to_proficiency_figure(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per subject the judged trials it took to proficiency; not yet proficient subjects show
    their judged trials so far, hatched."""
    if not rows:
        raise style.FigureInputError("the cohort has no subjects")
    codes = [r["code"] for r in rows]
    fig = go.Figure()
    fig.add_trace(
        go.Bar(
            y=codes,
            x=[r["trials_to_proficiency"] or 0 for r in rows],
            orientation="h",
            marker={"color": style.GREEN},
            name="proficient after (trials)",
        )
    )
    fig.add_trace(
        go.Bar(
            y=codes,
            x=[0 if r["proficient"] else r["judged"] for r in rows],
            orientation="h",
            marker={"color": style.GREY, "pattern": {"shape": "/"}},
            name="not yet proficient: judged trials so far",
        )
    )
    fig.update_layout(
        style.base_layout("Trials to proficiency", "judged practice trials (trials)", "subject")
        | {"barmode": "overlay", "height": 160 + 28 * len(rows)}
    )
    fig.update_yaxes(type="category", autorange="reversed")
    return style.to_dict(fig)


def self_assessment_figure(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per trial the trainee's own score, the model's predicted consensus score and the raters'
    mean, all on 0-3 (gaps where one is missing)."""
    if not rows:
        raise style.FigureInputError("a self-assessment figure needs at least one trial")
    labels = [r["label"] for r in rows]
    own = [(r["self_assessment"] or {}).get("score") for r in rows]
    series = (
        ("self-assessment", own, style.ORANGE, "diamond"),
        ("model (predicted consensus)", [r["model_score"] for r in rows], style.BLUE, "circle"),
        ("raters (mean)", [r["raters_mean"] for r in rows], style.GREEN, "square"),
    )
    fig = go.Figure()
    for name, values, colour, symbol in series:
        fig.add_trace(
            go.Scatter(
                x=labels,
                y=values,
                mode="lines+markers",
                name=name,
                connectgaps=False,
                line={"color": colour},
                marker={"symbol": symbol, "size": 10},
            )
        )
    fig.update_layout(style.base_layout("Self against model and raters", TRIAL_AXIS, SCORE_TITLE))
    fig.update_xaxes(type="category", categoryorder="array", categoryarray=labels)
    fig.update_yaxes(range=[-0.1, 3.1])
    return style.to_dict(fig)


def subject_progress_figures(progress: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The subject report's progression figures, keyed by name; those without data are absent."""
    figures: dict[str, dict[str, Any]] = {}
    if progress["trials"]:
        figures["outcome_strip"] = outcome_strip_figure(progress["trials"])
    assessed = [r for r in progress.get("self_assessment", []) if r["self_assessment"]]
    if assessed:
        figures["self_assessment"] = self_assessment_figure(progress["self_assessment"])
    tests = progress.get("tests")
    if tests is None:
        return figures
    figures["cusum"] = cusum_figure(
        [
            ("LC-CUSUM (competence)", tests["lc_cusum"], style.GREEN),
            ("Bernoulli CUSUM (deterioration, relapse)", tests["cusum"], style.VERMILLION),
        ]
    )
    if tests["gaussian"] is not None:
        figures["gaussian"] = gaussian_figure(tests["gaussian"])
    judged = set(tests["sequence"])
    scores = [t["outcome"]["score"] for t in progress["trials"] if t["trial_id"] in judged]
    if scores and all(s is not None for s in scores):
        score_rule = (progress["criterion"] or {}).get("rule", {}).get("score")
        figures["curve"] = curve_figure(
            scores,
            tests["curve"],
            threshold=score_rule["threshold"] if score_rule else None,
            experts=progress.get("experts_level"),
        )
    return figures
