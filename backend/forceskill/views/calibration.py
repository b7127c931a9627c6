"""The load-test figure: readings against load with the fitted line, hysteresis and residuals.

Top panel: every reading (small markers), the mean reading per step while loading and while
unloading (the gap between the two curves is the hysteresis) and the least-squares line
``counts = sensitivity * load + offset`` fitted to the loading readings (thesis section 5.2).
Bottom panel: mean reading minus the fitted line per step, in counts, whose largest loading
value over the full-scale output is the non-linearity.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from forceskill.instrument.calibration import Calibration, LoadStep, LoadTest
from forceskill.views.style import to_dict

BLUE = "#0072b2"
ORANGE = "#e69f00"
INK = "#1d232b"
MUTED = "#5b6572"
"""Okabe-Ito colours of frontend/static/css/app.css: loading, unloading, fit, readings."""


def _means(steps: tuple[LoadStep, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Loads (N) and mean readings (counts) per step, ascending in load; shapes (n_steps,)."""
    ordered = sorted(steps, key=lambda s: s.load_n)
    return (
        np.array([s.load_n for s in ordered]),
        np.array([float(np.mean(s.readings)) for s in ordered]),
    )


def load_test_figure(
    test: LoadTest, calibration: Calibration, *, simulated: bool = False
) -> dict[str, Any]:
    """Plotly figure (JSON-safe dict with ``data`` and ``layout``, plain number lists) of a test.

    Parameters
    ----------
    test : LoadTest
        The recorded steps, loading and optionally unloading.
    calibration : Calibration
        The line fitted to ``test`` (its report gives the percentages in the title).
    simulated : bool
        Whether the readings came from a simulated unit; said in the title.
    """
    figure = make_subplots(
        rows=2,
        cols=1,
        shared_xaxes=True,
        row_heights=[0.68, 0.32],
        vertical_spacing=0.08,
    )
    loads = np.concatenate([np.full(s.readings.size, s.load_n) for s in test.steps])
    readings = np.concatenate([s.readings for s in test.steps])
    figure.add_trace(
        go.Scatter(
            x=loads.tolist(),
            y=readings.tolist(),
            mode="markers",
            name="Readings",
            marker={"size": 4, "color": MUTED, "opacity": 0.45},
            hovertemplate="%{x:.3f} N: %{y:.0f} counts<extra>reading</extra>",
        ),
        row=1,
        col=1,
    )
    span = np.array([0.0, float(loads.max())])
    figure.add_trace(
        go.Scatter(
            x=span.tolist(),
            y=calibration.newtons_to_counts(span).tolist(),
            mode="lines",
            name=f"Fit: {calibration.sensitivity_counts_per_n:,.0f} counts/N",
            line={"color": INK, "dash": "dash", "width": 1.5},
            hoverinfo="skip",
        ),
        row=1,
        col=1,
    )
    for steps, name, colour, symbol in (
        (test.loading, "Loading", BLUE, "circle"),
        (test.unloading, "Unloading", ORANGE, "diamond"),
    ):
        if not steps:
            continue
        x, y = _means(steps)
        figure.add_trace(
            go.Scatter(
                x=x.tolist(),
                y=y.tolist(),
                mode="lines+markers",
                name=f"{name} (mean)",
                line={"color": colour, "width": 2},
                marker={"symbol": symbol, "size": 8, "color": colour},
                legendgroup=name,
                hovertemplate="%{x:.3f} N: %{y:.0f} counts<extra>" + name.lower() + "</extra>",
            ),
            row=1,
            col=1,
        )
        figure.add_trace(
            go.Scatter(
                x=x.tolist(),
                y=(y - calibration.newtons_to_counts(x)).tolist(),
                mode="lines+markers",
                name=f"{name} residual",
                line={"color": colour, "width": 2},
                marker={"symbol": symbol, "size": 7, "color": colour},
                legendgroup=name,
                showlegend=False,
                hovertemplate="%{x:.3f} N: %{y:+.1f} counts<extra>" + name.lower() + "</extra>",
            ),
            row=2,
            col=1,
        )
    figure.add_hline(y=0, line={"color": MUTED, "width": 1}, row=2, col=1)
    figure.update_xaxes(title_text="Load (N)", row=2, col=1, rangemode="tozero")
    figure.update_xaxes(rangemode="tozero", row=1, col=1)
    figure.update_yaxes(title_text="Reading (counts)", row=1, col=1)
    figure.update_yaxes(title_text="Residual (counts)", row=2, col=1, zeroline=False)
    figure.update_layout(
        title=_title(calibration, simulated)
        | {
            "font": {"size": 14},
            "x": 0.01,
            "y": 0.955,
            "yanchor": "top",
        },
        template="simple_white",
        margin={"l": 70, "r": 20, "t": 100, "b": 50},
        legend={"orientation": "h", "yanchor": "bottom", "y": 1.02, "x": 0, "xanchor": "left"},
        hovermode="closest",
        font={"family": "system-ui, sans-serif", "size": 12, "color": INK},
    )
    return to_dict(figure)


def _title(calibration: Calibration, simulated: bool) -> dict[str, Any]:
    """Sensitivity in the title, the report's percentages as its subtitle (short enough for
    tablets)."""
    prefix = "Simulated load test" if simulated else "Load test"
    title = f"{prefix}: {calibration.sensitivity_counts_per_n:,.0f} counts/N"
    report = calibration.report
    if report is None:
        return {"text": title}
    parts = [f"non-linearity {report.nonlinearity_pct_fs:.2f} % FS"]
    if report.hysteresis_pct_fs is not None:
        parts.append(f"hysteresis {report.hysteresis_pct_fs:.2f} % FS")
    parts.append(f"accuracy {report.accuracy_pct_fs:.2f} % FS")
    details = " · ".join(parts)
    return {"text": title, "subtitle": {"text": details, "font": {"size": 12, "color": MUTED}}}
