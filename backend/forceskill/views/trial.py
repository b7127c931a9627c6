"""Figures of one trial's report: force profiles, virtual motion, the fitted model, the synthetic
envelope, features on the reference cohort and predicted expert scores."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from forceskill.analysis.maxwell import virtual_displacement, virtual_velocity
from forceskill.views import style
from forceskill.views.style import FigureInputError

FEATURE_LABELS = {
    "abruptness": "Abruptness",
    "smoothness": "Smoothness",
    "energy": "Energy",
    "confidence": "Confidence",
    "amplitude": "Amplitude",
    "consistency": "Consistency",
}
METHOD_LABELS = {
    "nearest_neighbour": "nearest neighbour",
    "linear_interpolation": "linear interpolation",
    "k_nearest_neighbours": "3 nearest neighbours",
    "ridge": "ridge regression",
}
MODEL_UNIT = "a.u."  # virtual motion of the normalised force (E = 1, eta = 0.5)


def _time(n_samples: int, dt: float) -> np.ndarray:
    return np.arange(n_samples) * dt


def force_profiles_figure(
    profiles: Sequence[Sequence[float]],
    dt: float,
    unit: str,
    sides: Sequence[str] = (),
    window_s: float | None = None,
) -> dict[str, Any]:
    """Every incision's force and their mean +- SD.

    Parameters
    ----------
    profiles : sequence of sequences, (n_incisions, n_samples_i)
        Onset-aligned forces; lengths may differ (the mean uses what is there).
    dt : float
        Sampling step (s).
    unit : str
        "newton" or "normalised".
    sides : sequence of str, optional
        "upper"/"lower" per incision, to colour the cuts.
    window_s : float, optional
        End of the analysis window (s), marked when the profiles run past it.
    """
    data = style.as_profiles(profiles)
    x = _time(data.shape[1], dt)
    fig = go.Figure()
    for i, row in enumerate(data):
        side = sides[i] if i < len(sides) else "upper"
        fig.add_trace(
            go.Scatter(
                x=x,
                y=row,
                mode="lines",
                name=f"incision {i + 1} ({side})",
                line={
                    "color": style.rgba(style.SIDE_COLOURS.get(side, style.GREY), 0.45),
                    "width": 1,
                },
                legendgroup=side,
                showlegend=False,
                hovertemplate=f"incision {i + 1} ({side})\n%{{x:.2f}} s, %{{y:.3f}}<extra></extra>",
            )
        )
    mean, sd = style.mean_sd(data)
    for trace in style.band_traces(x, mean, sd, style.INK, "mean", "mean"):
        fig.add_trace(trace)
    title = "Force profiles (newtons)" if unit == "newton" else "Force profiles (normalised)"
    layout = style.base_layout(
        f"{title}: {len(data)} incisions", style.TIME_TITLE, style.force_title(unit)
    )
    if window_s is not None and window_s < x[-1]:
        layout["shapes"] = [
            {
                "type": "line",
                "x0": window_s,
                "x1": window_s,
                "yref": "paper",
                "y0": 0,
                "y1": 1,
                "line": {"color": style.GREY, "dash": "dash", "width": 1.5},
            }
        ]
        layout["annotations"] = [
            {
                "x": window_s,
                "y": 1,
                "yref": "paper",
                "text": "end of the model's window",
                "showarrow": False,
                "xanchor": "left",
                "yanchor": "bottom",
                "font": {"color": style.GREY, "size": 12},
            }
        ]
    fig.update_layout(layout)
    return style.to_dict(fig)


def virtual_motion_figure(
    profiles: Sequence[Sequence[float]], dt: float, stiffness: float, damping: float
) -> dict[str, Any]:
    """Virtual displacement (5.5) and velocity of the normalised profiles the model was fitted to.

    Parameters
    ----------
    profiles : sequence of sequences, (n_incisions, n_samples)
        Normalised forces cropped to the fit's window (equal lengths).
    dt, stiffness, damping : float
        Sampling step (s) and the Maxwell ``E``, ``eta`` of the fit.
    """
    data = style.as_profiles(profiles)
    if np.isnan(data).any():
        raise FigureInputError("virtual motion needs profiles of equal length (crop them first)")
    displacement = virtual_displacement(data, dt, stiffness, damping)
    velocity = virtual_velocity(data, dt, stiffness, damping)
    fig = make_subplots(
        rows=2,
        cols=1,
        shared_xaxes=True,
        vertical_spacing=0.1,
        subplot_titles=("virtual displacement x", "virtual velocity v = dx/dt"),
    )
    for row, values, colour in ((1, displacement, style.BLUE), (2, velocity, style.VERMILLION)):
        x = _time(values.shape[1], dt)
        for i, profile in enumerate(values):
            fig.add_trace(
                go.Scatter(
                    x=x,
                    y=profile,
                    mode="lines",
                    showlegend=False,
                    line={"color": style.rgba(colour, 0.3), "width": 1},
                    name=f"incision {i + 1}",
                ),
                row=row,
                col=1,
            )
        mean, sd = style.mean_sd(values)
        for trace in style.band_traces(x, mean, sd, colour, "mean", f"mean{row}"):
            trace.showlegend = False
            fig.add_trace(trace, row=row, col=1)
    fig.update_layout(
        style.base_layout(
            "Virtual displacement and velocity (Maxwell body, eq. 5.5)", style.TIME_TITLE, ""
        )
        | {"height": 460}
    )
    style.style_subplot_axes(fig, style.TIME_TITLE, "")
    fig.update_yaxes(title_text=f"displacement ({MODEL_UNIT})", row=1, col=1)
    fig.update_yaxes(title_text=f"velocity ({MODEL_UNIT}/s)", row=2, col=1)
    fig.update_xaxes(title_text="", row=1, col=1)
    return style.to_dict(fig)


def model_figure(
    velocity: np.ndarray,
    means: Sequence[float],
    variances: Sequence[float],
    stationary: Sequence[float],
) -> dict[str, Any]:
    """Observed virtual velocities against the fitted regimes ``pi_k N(v_k, sigma_k^2)`` (5.3).

    Parameters
    ----------
    velocity : ndarray, shape (n_incisions, n_samples - 1)
        The observations of the HMM.
    means, variances, stationary : sequence of float, shape (n_states,)
        Regime means, variances and stationary shares of the fit.
    """
    v = np.asarray(velocity, dtype=float).ravel()
    v = v[np.isfinite(v)]
    if v.size < 2:
        raise FigureInputError("the model figure needs at least two velocity samples")
    sds = np.sqrt(np.asarray(variances, dtype=float))
    low = min(v.min(), min(m - 3 * s for m, s in zip(means, sds, strict=True)))
    high = max(v.max(), max(m + 3 * s for m, s in zip(means, sds, strict=True)))
    grid = np.linspace(low, high, 300)
    fig = go.Figure(
        go.Histogram(
            x=v,
            histnorm="probability density",
            nbinsx=60,
            name="observed velocity",
            marker={"color": style.rgba(style.GREY, 0.45)},
        )
    )
    names = ("L (lower level)", "U (upper level)") if len(means) == 2 else None
    total = np.zeros_like(grid)
    for k, (mean, sd, share) in enumerate(zip(means, sds, stationary, strict=True)):
        density = share * np.exp(-0.5 * ((grid - mean) / sd) ** 2) / (sd * np.sqrt(2 * np.pi))
        total += density
        name = names[k] if names else f"regime {k + 1}"
        fig.add_trace(
            go.Scatter(
                x=grid,
                y=density,
                mode="lines",
                name=f"regime {name}",
                line={"color": style.SEQUENCE[k % len(style.SEQUENCE)], "width": 2.5},
            )
        )
    fig.add_trace(
        go.Scatter(
            x=grid,
            y=total,
            mode="lines",
            name="model (mixture)",
            line={"color": style.INK, "width": 2, "dash": "dash"},
        )
    )
    fig.update_layout(
        style.base_layout(
            "Fitted model: velocity regimes",
            f"virtual velocity ({MODEL_UNIT}/s)",
            f"probability density (s/{MODEL_UNIT})",
            bargap=0.02,
        )
    )
    return style.to_dict(fig)


def synthetic_envelope_figure(
    observed: Sequence[Sequence[float]],
    synthetic: Sequence[Sequence[float]],
    dt: float,
    unit: str,
    check: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Observed against synthetic force envelopes (mean +- SD and min-max), Fig. 5.4d.

    Parameters
    ----------
    observed : (n_incisions, n_samples) forces the model was fitted to, in `unit`.
    synthetic : (n_synthetic, n_samples') forces sampled from the fit, in `unit`.
    dt : float
        Sampling step (s).
    check : mapping, optional
        ``PredictiveCheck.to_dict()``; its coverage goes into the title.
    """
    fig = go.Figure()
    entries = ((observed, style.BLUE, "observed"), (synthetic, style.ORANGE, "synthetic"))
    for profiles, colour, name in entries:
        data = style.as_profiles(profiles, name)
        x = _time(data.shape[1], dt)
        low, high = np.nanmin(data, axis=0), np.nanmax(data, axis=0)
        fig.add_trace(
            go.Scatter(
                x=np.concatenate([x, x[::-1]]),
                y=np.concatenate([high, low[::-1]]),
                fill="toself",
                fillcolor=style.rgba(colour, 0.08),
                line={"color": style.rgba(colour, 0.5), "width": 1, "dash": "dot"},
                name=f"{name} min-max",
                legendgroup=name,
                hoverinfo="skip",
            )
        )
        mean, sd = style.mean_sd(data)
        for trace in style.band_traces(x, mean, sd, colour, f"{name} mean", name):
            fig.add_trace(trace)
    title = "Synthetic against observed envelope"
    if check:
        title += (
            f": band coverage {100 * check['band_coverage']:.0f} %, "
            f"mean inside {100 * check['mean_inside']:.0f} %"
        )
    fig.update_layout(style.base_layout(title, style.TIME_TITLE, style.force_title(unit)))
    return style.to_dict(fig)


def _toward_colour(toward: bool | None) -> str:
    """Percentile colour: green toward the surgeons, vermillion away, ink where the reference
    supports no direction (the surgeons do not all lie on one side)."""
    return style.INK if toward is None else style.GREEN if toward else style.VERMILLION


def feature_positions_figure(
    positions: Sequence[Mapping[str, Any]],
    reference_features: Sequence[Sequence[float]],
    reference_roles: Sequence[str],
    reference_labels: Sequence[str],
) -> dict[str, Any]:
    """The trial's six features on the reference cohort, with the surgeons' range (thesis 6.3.1).

    Parameters
    ----------
    positions : sequence of ``FeaturePosition`` dicts (name, value, percentile, surgeon_*,
        toward_surgeons: percentiles are coloured toward / away from the surgeons)
    reference_features : (n_reference, 6) features of the reference trials, FEATURE_NAMES order
    reference_roles, reference_labels : (n_reference,) role and label of each reference trial
    """
    if not positions:
        raise FigureInputError("no feature positions to draw")
    reference = np.asarray(reference_features, dtype=float)
    names = [FEATURE_LABELS.get(p["name"], p["name"]) for p in positions]
    fig = go.Figure()
    for j, position in enumerate(positions):
        if position.get("surgeon_min") is not None:
            fig.add_trace(
                go.Scatter(
                    x=[position["surgeon_min"], position["surgeon_max"]],
                    y=[names[j]] * 2,
                    mode="lines",
                    line={"color": style.rgba(style.GREEN, 0.45), "width": 14},
                    name="surgeons' range (lowest to highest of "
                    f"{position.get('n_surgeon_trials', 0)} surgeon trials)",
                    legendgroup="surgeons",
                    showlegend=j == 0,
                    hovertemplate="surgeons' range %{x:.2f}<extra></extra>",
                )
            )
    for role in sorted(set(reference_roles)):
        chosen = [i for i, r in enumerate(reference_roles) if r == role]
        fig.add_trace(
            go.Scatter(
                x=[reference[i, j] for j in range(len(positions)) for i in chosen],
                y=[names[j] for j in range(len(positions)) for _ in chosen],
                customdata=[reference_labels[i] for _ in positions for i in chosen],
                mode="markers",
                name=f"reference: {role}",
                marker={
                    "color": style.ROLE_COLOURS.get(role, style.GREY),
                    "size": 8,
                    "opacity": 0.55,
                    "symbol": "circle",
                },
                hovertemplate="%{customdata}: %{x:.2f}<extra>" + role + "</extra>",
            )
        )
    fig.add_trace(
        go.Scatter(
            x=[p["value"] for p in positions],
            y=names,
            mode="markers+text",
            text=[f"P{p['percentile']:.0f}" for p in positions],
            textposition="top center",
            textfont={"color": [_toward_colour(p.get("toward_surgeons")) for p in positions]},
            cliponaxis=False,  # the top feature's percentile sits above the plot area
            name="this trial (percentile)",
            marker={
                "color": style.VERMILLION,
                "size": 15,
                "symbol": "diamond",
                "line": {"color": style.INK, "width": 1},
            },
            hovertemplate="%{y}: %{x:.2f} (%{text})<extra>this trial</extra>",
        )
    )
    layout = style.base_layout(
        "Features on the reference cohort", f"feature value ({style.FEATURE_UNIT})", "feature"
    )
    layout["yaxis"] |= {"autorange": "reversed", "categoryorder": "array", "categoryarray": names}
    fig.update_layout(layout | {"height": 420})
    return style.to_dict(fig)


def _target_label(target: str) -> str:
    return "consensus" if target == "consensus" else f"expert {target}"


def predictions_figure(evidence: Mapping[str, Any]) -> dict[str, Any]:
    """One answer per expert and the consensus, as the reference's stored evidence allows it.

    Parameters
    ----------
    evidence : mapping
        A trial's answers (``services.assessment.evidence_answers.trial_answers``, state
        ``ready``). A reliable target (Holm-corrected permutation p below 0.05) gets its
        predicted score with its CV+ interval and, beside it in grey, the interval of always
        guessing the average; any other gets no marker, only the plain-words sentence with its p.
    """
    answers = evidence["targets"]
    if not answers:
        raise FigureInputError("no predictions to draw: the reference has no judged targets")
    targets = list(answers)
    names = [_target_label(t) for t in targets]
    shown = [t for t in targets if answers[t]["reliable"]]
    fig = go.Figure()
    if shown:
        rows = [answers[t] for t in shown]
        for key, name, colour, offset in (
            ("", "predicted score (bar: CV+ interval)", style.BLUE, -0.12),
            ("constant_", "always guessing the average (bar: its interval)", style.GREY, 0.12),
        ):
            centre = [a["score" if not key else "constant"] for a in rows]
            fig.add_trace(
                go.Scatter(
                    x=[targets.index(t) + offset for t in shown],
                    y=centre,
                    error_y={
                        "type": "data",
                        "symmetric": False,
                        "array": [a[f"{key}high"] - c for a, c in zip(rows, centre, strict=True)],
                        "arrayminus": [
                            c - a[f"{key}low"] for a, c in zip(rows, centre, strict=True)
                        ],
                        "thickness": 1.5,
                        "width": 6,
                    },
                    mode="markers",
                    name=name,
                    customdata=[
                        [_target_label(t), a[f"{key}low"], a[f"{key}high"]]
                        for t, a in zip(shown, rows, strict=True)
                    ],
                    marker={
                        "size": 13 if not key else 9,
                        "color": colour,
                        "symbol": [
                            "circle" if a["headline"] or key else "circle-open" for a in rows
                        ],
                        "line": {"width": 2},
                    },
                    hovertemplate="%{customdata[0]}: %{y:.1f} (interval %{customdata[1]:.1f} "
                    "to %{customdata[2]:.1f})<extra></extra>",
                )
            )
    annotations = [
        {
            "x": targets.index(t),
            "y": 1.5,
            "text": (
                "force does not predict\nthis score better than\nthe average yet\n"
                f"(p = {answers[t]['permutation_p_holm']:.2f})"
            ),
            "showarrow": False,
            "font": {"color": style.GREY, "size": 11},
            "hovertext": answers[t]["statement"],
        }
        for t in targets
        if not answers[t]["reliable"]
    ]
    level = float(evidence["level"])
    layout = style.base_layout(
        f"Predicted expert scores (bars: {100 * level:.0f} % CV+ interval; grey: the average's)",
        "expert rater",
        "predicted " + style.SCORE_TITLE,
    )
    layout["yaxis"] |= {"range": [-0.15, 3.15], "dtick": 1}
    layout["xaxis"] |= {
        "tickvals": list(range(len(names))),
        "ticktext": names,
        "range": [-0.5, len(names) - 0.5],
        "zeroline": False,
    }
    layout["annotations"] = annotations
    layout["height"] = 420
    fig.update_layout(layout)
    return style.to_dict(fig)


class TrialReportData(Protocol):
    """What :func:`trial_figures` needs (``services.reports.TrialReport`` provides it)."""

    calibrated: bool
    dt: float
    sides: list[str]
    profiles_newton: list[list[float]] | None
    profiles_normalised: list[list[float]]
    fitted_normalised: list[list[float]]
    fitted_observed: list[list[float]]
    fit: dict[str, Any]
    analysis: dict[str, Any]
    evidence: dict[str, Any]
    synthetic_force: list[list[float]]
    reference_features: list[list[float]]
    reference_roles: list[str]
    reference_labels: list[str]


def trial_figures(report: TrialReportData) -> dict[str, dict[str, Any]]:
    """Every figure of the trial report, keyed by name (``force_newton`` only when calibrated)."""
    settings = report.fit["settings"]
    dt = float(settings["dt"])
    unit = "newton" if report.calibrated else "normalised"
    window_s = (len(report.fitted_normalised[0]) - 1) * dt
    figures: dict[str, dict[str, Any]] = {}
    if report.calibrated and report.profiles_newton is not None:
        figures["force_newton"] = force_profiles_figure(
            report.profiles_newton, report.dt, "newton", report.sides, window_s
        )
    figures["force_normalised"] = force_profiles_figure(
        report.profiles_normalised, report.dt, "normalised", report.sides, window_s
    )
    stiffness, damping = float(settings["stiffness"]), float(settings["damping"])
    figures["virtual_motion"] = virtual_motion_figure(
        report.fitted_normalised, dt, stiffness, damping
    )
    velocity = virtual_velocity(np.asarray(report.fitted_normalised), dt, stiffness, damping)
    figures["model"] = model_figure(
        velocity, report.fit["means"], report.fit["variances"], report.fit["stationary"]
    )
    figures["synthetic"] = synthetic_envelope_figure(
        report.fitted_observed,
        report.synthetic_force,
        dt,
        unit,
        report.analysis["predictive_check"],
    )
    figures["features"] = feature_positions_figure(
        report.analysis["positions"],
        report.reference_features,
        report.reference_roles,
        report.reference_labels,
    )
    if report.evidence["state"] == "ready" and report.evidence["targets"]:
        figures["predictions"] = predictions_figure(report.evidence)
    return figures
