"""Robot lab figures: rho studies (Figs. 6.4-6.6), DMP rollouts (ch. 4), media (ch. 3).

Every builder takes plain results (optimiser posteriors, rollout arrays, experiment results) and
returns a JSON-safe plotly figure dict. Axes carry units: positions in mm, time in s, angles in
degrees, forces in N, the lateral blade speed in m/s. Simulated results say so in the title.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots
from scipy import stats

from forceskill.analysis.features import FEATURE_NAMES
from forceskill.robot.bayesopt import Posterior
from forceskill.robot.medium import MediumExperimentResult
from forceskill.robot.sawing import PoseTrajectory as SawingTrajectory
from forceskill.robot.so3 import matrices_to_euler_xyz
from forceskill.views.style import (
    BLUE,
    FONT,
    GREEN,
    GREY,
    INK,
    ORANGE,
    PURPLE,
    SEQUENCE,
    SKY,
    VERMILLION,
    FigureInputError,
    axis,
    rgba,
    to_dict,
)

RHO_TITLE = "sawing parameter rho (1 = pronounced sawing … 10 = smooth)"
KIND_COLOURS = {
    "demonstration": INK,
    "regular": ORANGE,
    "constrained": VERMILLION,
    "optimised": BLUE,
}
KIND_DASHES = {
    "demonstration": "dot",
    "regular": "solid",
    "constrained": "dash",
    "optimised": "solid",
}
FRAME_COLOURS = (VERMILLION, GREEN, SKY)
"""Blade axes x_b, y_b, z_b drawn along the path (c = R y_b is the lateral axis, 4.16)."""
MAX_POINTS = 600
RESIDUAL_FLOOR = 1e-18
SIMULATED_PREFIX = "SIMULATED · "


def _layout(figure: go.Figure, title: str, height: int, **extra: Any) -> dict[str, Any]:
    figure.update_layout(
        title={"text": title, "x": 0, "xanchor": "left", "font": {"size": 15}},
        font={"family": FONT, "size": 12, "color": INK},
        paper_bgcolor="#FFFFFF",
        plot_bgcolor="#FFFFFF",
        margin={"l": 64, "r": 24, "t": 64, "b": 56},
        legend={"orientation": "h", "y": -0.16, "x": 0, "yanchor": "top"},
        height=height,
        **extra,
    )
    return to_dict(figure)


def _thin(n: int, limit: int = MAX_POINTS) -> np.ndarray:
    """Indices of at most ``limit`` evenly spaced samples out of ``n``, ends included."""
    return np.unique(np.linspace(0, n - 1, min(n, limit)).round().astype(int))


def posterior_figure(
    posterior: Posterior, objective: str, unit: str, *, simulated: bool
) -> dict[str, Any]:
    """GP posterior with its 95 % band, observations, the next rho and EI (Figs. 6.4 / 6.5).

    Parameters
    ----------
    posterior : Posterior
        One iteration's snapshot (grid and band shape (grid_size,), observations (iteration,)).
    objective, unit : str
        Objective label and the unit of its values, for the axis title.
    simulated : bool
        Whether the observations came from the phantom.
    """
    figure = make_subplots(rows=2, cols=1, shared_xaxes=True, row_heights=[0.7, 0.3])
    grid = posterior.grid
    figure.add_trace(
        go.Scatter(
            x=np.concatenate([grid, grid[::-1]]),
            y=np.concatenate([posterior.upper, posterior.lower[::-1]]),
            fill="toself",
            fillcolor=rgba(BLUE, 0.16),
            line={"width": 0},
            hoverinfo="skip",
            name="95 % band",
        ),
        row=1,
        col=1,
    )
    figure.add_trace(
        go.Scatter(x=grid, y=posterior.mean, line={"color": BLUE, "width": 2.5}, name="GP mean"),
        row=1,
        col=1,
    )
    figure.add_trace(
        go.Scatter(
            x=posterior.rhos,
            y=posterior.values,
            mode="markers",
            marker={"color": INK, "size": 9, "symbol": "circle"},
            name="observations",
            hovertemplate="rho %{x:.2f}: %{y:.3f}<extra>observation</extra>",
        ),
        row=1,
        col=1,
    )
    figure.add_trace(
        go.Scatter(
            x=grid,
            y=posterior.acquisition,
            line={"color": ORANGE, "width": 2},
            name="expected improvement",
            fill="tozeroy",
            fillcolor=rgba(ORANGE, 0.15),
        ),
        row=2,
        col=1,
    )
    for row in (1, 2):
        figure.add_vline(
            x=posterior.next_rho, line={"color": GREEN, "width": 2, "dash": "dash"}, row=row, col=1
        )
    figure.add_trace(
        go.Scatter(
            x=[None],
            y=[None],
            mode="lines",
            line={"color": GREEN, "dash": "dash"},
            name=f"next rho = {posterior.next_rho:.2f} ({posterior.chosen_by})",
        ),
        row=1,
        col=1,
    )
    figure.update_xaxes(**axis(RHO_TITLE), row=2, col=1)
    figure.update_xaxes(**axis(""), row=1, col=1)
    figure.update_yaxes(**axis(f"{objective} ({unit})"), row=1, col=1)
    figure.update_yaxes(**axis("EI (objective units)"), row=2, col=1)
    best = (
        f"best rho {posterior.best_rho:.2f} ({posterior.best_value:.3f})"
        if posterior.iteration
        else "no observations"
    )
    title = f"{objective}: GP posterior after {posterior.iteration} observation(s) · {best}"
    return _layout(figure, (SIMULATED_PREFIX if simulated else "") + title, 520)


def _pearson(x: np.ndarray, y: np.ndarray) -> str:
    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return "r n/a"
    r, p = stats.pearsonr(x, y)
    return f"r = {r:+.2f}, p = {p:.2g}"


def rho_features_figure(
    rhos: Sequence[float], coordinates: Sequence[Mapping[str, float]], *, simulated: bool
) -> dict[str, Any]:
    """Each force feature against rho with Pearson r (thesis Fig. 6.6).

    Parameters
    ----------
    rhos : sequence of float, length n
    coordinates : sequence of dict, length n
        Force-model coordinates of the trial(s) run at each rho (features by name).
    """
    if len(rhos) != len(coordinates):
        raise FigureInputError("need one set of coordinates per rho")
    x = np.asarray(rhos, dtype=float)
    columns = {name: np.array([c[name] for c in coordinates]) for name in FEATURE_NAMES}
    titles = [f"{name.capitalize()} · {_pearson(x, y)}" for name, y in columns.items()]
    figure = make_subplots(rows=2, cols=3, subplot_titles=titles, horizontal_spacing=0.08)
    for index, (name, y) in enumerate(columns.items()):
        row, col = divmod(index, 3)
        figure.add_trace(
            go.Scatter(
                x=x,
                y=y,
                mode="markers",
                marker={"color": SEQUENCE[index], "size": 8},
                name=name,
                showlegend=False,
                hovertemplate="rho %{x:.2f}: %{y:.3f}<extra>" + name + "</extra>",
            ),
            row=row + 1,
            col=col + 1,
        )
        figure.update_xaxes(**axis("rho (1)"), row=row + 1, col=col + 1)
        figure.update_yaxes(**axis(f"{name} (standardised units)"), row=row + 1, col=col + 1)
    title = "Force features against rho (Fig. 6.6)"
    return _layout(figure, (SIMULATED_PREFIX if simulated else "") + title, 560)


def sawing_trajectories_figure(
    trajectories: Mapping[float, SawingTrajectory], *, simulated: bool = True
) -> dict[str, Any]:
    """Trajectories generated for several rho: tip path, height and pitch over time (6.1-6.4)."""
    if not trajectories:
        raise FigureInputError("need at least one generated trajectory")
    figure = make_subplots(
        rows=1,
        cols=3,
        subplot_titles=("Tip path (top view)", "Height z", "Pitch"),
        horizontal_spacing=0.08,
    )
    for index, (rho, path) in enumerate(sorted(trajectories.items())):
        colour = SEQUENCE[index % len(SEQUENCE)]
        name = f"rho = {rho:g}"
        style = {"line": {"color": colour, "width": 2}, "legendgroup": name}
        figure.add_trace(go.Scatter(x=path.x, y=path.y, name=name, **style), row=1, col=1)
        for col, values in ((2, path.z), (3, path.pitch)):
            figure.add_trace(
                go.Scatter(x=path.t, y=values, name=name, showlegend=False, **style),
                row=1,
                col=col,
            )
    figure.update_xaxes(**axis("x (mm)"), row=1, col=1)
    figure.update_yaxes(**axis("y (mm)", scaleanchor="x", scaleratio=1), row=1, col=1)
    figure.update_xaxes(**axis("time (s)"), row=1, col=2)
    figure.update_yaxes(**axis("z (mm)"), row=1, col=2)
    figure.update_xaxes(**axis("time (s)"), row=1, col=3)
    figure.update_yaxes(**axis("pitch (deg)"), row=1, col=3)
    title = "Generated excision trajectories (upper arc) for several rho"
    return _layout(figure, (SIMULATED_PREFIX if simulated else "") + title, 420)


Path = tuple[str, np.ndarray, np.ndarray, np.ndarray]
"""A named pose path: kind, times (n,) in s, positions (n, 3) in m, rotations (n, 3, 3)."""


def _check_paths(paths: Sequence[Path]) -> None:
    if not paths:
        raise FigureInputError("need the demonstration or at least one rollout")
    for kind, t, positions, rotations in paths:
        n = len(t)
        if positions.shape != (n, 3) or rotations.shape != (n, 3, 3) or n < 2:
            raise FigureInputError(f"path {kind!r} has inconsistent shapes")


def _frame_segments(
    positions_mm: np.ndarray, rotations: np.ndarray, column: int, length_mm: float, count: int
) -> tuple[list[float | None], ...]:
    """Line segments of one blade axis at ``count`` points along a path (None-separated)."""
    xs: list[float | None] = []
    ys: list[float | None] = []
    zs: list[float | None] = []
    for k in _thin(len(positions_mm), count):
        tip = positions_mm[k] + length_mm * rotations[k][:, column]
        for values, a, b in ((xs, 0, 0), (ys, 1, 1), (zs, 2, 2)):
            values.extend([float(positions_mm[k][a]), float(tip[b]), None])
    return xs, ys, zs


def dmp_3d_figure(paths: Sequence[Path], frames: int = 14) -> dict[str, Any]:
    """Demonstration and rollouts in 3D (mm) with blade frames along each path (4.16)."""
    _check_paths(paths)
    figure = go.Figure()
    extent = max(float(np.ptp(p[2], axis=0).max()) for p in paths) * 1000.0
    length = 0.06 * max(extent, 1e-6)
    for kind, _, positions, rotations in paths:
        mm = positions * 1000.0
        index = _thin(len(mm))
        colour = KIND_COLOURS.get(kind, PURPLE)
        figure.add_trace(
            go.Scatter3d(
                x=mm[index, 0],
                y=mm[index, 1],
                z=mm[index, 2],
                mode="lines",
                name=kind,
                legendgroup=kind,
                line={"color": colour, "width": 5, "dash": KIND_DASHES.get(kind, "solid")},
            )
        )
        for column, (axis_name, axis_colour) in enumerate(
            zip(("x_b", "y_b", "z_b"), FRAME_COLOURS, strict=True)
        ):
            xs, ys, zs = _frame_segments(mm, rotations, column, length, frames)
            figure.add_trace(
                go.Scatter3d(
                    x=xs,
                    y=ys,
                    z=zs,
                    mode="lines",
                    name=f"{kind} {axis_name}",
                    legendgroup=kind,
                    showlegend=False,
                    hoverinfo="skip",
                    line={"color": axis_colour, "width": 3},
                )
            )
    scene = {
        "xaxis": {"title": {"text": "x (mm)"}},
        "yaxis": {"title": {"text": "y (mm)"}},
        "zaxis": {"title": {"text": "z (mm)"}},
        "aspectmode": "data",
    }
    title = "Blade path in 3D with blade frames (x_b vermillion, y_b green = c, z_b sky)"
    return _layout(figure, title, 560, scene=scene)


def dmp_traces_figure(paths: Sequence[Path]) -> dict[str, Any]:
    """Position (mm) and orientation (roll, pitch, yaw in degrees) over time, per path."""
    _check_paths(paths)
    names = ("x", "y", "z", "roll", "pitch", "yaw")
    figure = make_subplots(
        rows=2, cols=3, subplot_titles=names, shared_xaxes=True, vertical_spacing=0.12
    )
    for kind, t, positions, rotations in paths:
        index = _thin(len(t))
        angles = np.rad2deg(np.unwrap(matrices_to_euler_xyz(rotations[index]), axis=0))
        # Rounded to 1e-6 mm / deg so a constant angle is not autoscaled onto float noise.
        columns = np.round(np.column_stack([positions[index] * 1000.0, angles]), 6)
        colour = KIND_COLOURS.get(kind, PURPLE)
        for j in range(6):
            row, col = divmod(j, 3)
            figure.add_trace(
                go.Scatter(
                    x=t[index],
                    y=columns[:, j],
                    name=kind,
                    legendgroup=kind,
                    showlegend=j == 0,
                    line={"color": colour, "width": 2, "dash": KIND_DASHES.get(kind, "solid")},
                ),
                row=row + 1,
                col=col + 1,
            )
    for j, name in enumerate(names):
        row, col = divmod(j, 3)
        unit = "mm" if j < 3 else "deg"
        figure.update_yaxes(**axis(f"{name} ({unit})"), row=row + 1, col=col + 1)
        figure.update_xaxes(**axis("time (s)" if row == 1 else ""), row=row + 1, col=col + 1)
    return _layout(figure, "Position and orientation (extrinsic x-y-z angles) over time", 560)


def residual_figure(residuals: Sequence[tuple[str, np.ndarray, np.ndarray]]) -> dict[str, Any]:
    """Constraint residual ``|c^T p_dot|`` (4.16) in m/s on a log scale, per path.

    Values below :data:`RESIDUAL_FLOOR` (exact zeros included) are drawn at the floor.
    """
    if not residuals:
        raise FigureInputError("need at least one residual trace")
    figure = go.Figure()
    for kind, t, residual in residuals:
        index = _thin(len(t))
        figure.add_trace(
            go.Scatter(
                x=t[index],
                y=np.maximum(np.abs(residual[index]), RESIDUAL_FLOOR),
                name=f"{kind} (max {np.max(np.abs(residual)):.2e} m/s)",
                line={
                    "color": KIND_COLOURS.get(kind, PURPLE),
                    "width": 2,
                    "dash": KIND_DASHES.get(kind, "solid"),
                },
            )
        )
    figure.update_xaxes(**axis("time (s)"))
    figure.update_yaxes(**axis("|c^T p_dot| lateral blade speed (m/s)", type="log"))
    title = f"Non-holonomic constraint residual (floor {RESIDUAL_FLOOR:g} m/s)"
    return _layout(figure, title, 420)


def medium_figure(result: MediumExperimentResult) -> dict[str, Any]:
    """Open- against closed-loop success rate with Wilson 95 % intervals (chapter 3)."""
    rates = np.array([result.open_loop_rate, result.closed_loop_rate]) * 100.0
    low = np.array([result.open_loop_ci[0], result.closed_loop_ci[0]]) * 100.0
    high = np.array([result.open_loop_ci[1], result.closed_loop_ci[1]]) * 100.0
    figure = go.Figure(
        go.Bar(
            x=["open loop (nominal DMP)", "closed loop (classifier correction, 3.2)"],
            y=rates,
            marker={"color": [GREY, BLUE]},
            error_y={
                "type": "data",
                "symmetric": False,
                "array": high - rates,
                "arrayminus": rates - low,
                "color": INK,
            },
            text=[f"{r:.1f} %" for r in rates],
            textposition="outside",
            hovertemplate="%{x}: %{y:.1f} %<extra></extra>",
        )
    )
    figure.update_xaxes(**axis("controller"))
    figure.update_yaxes(**axis("cut success rate (%)", range=[0, 105]))
    title = (
        f"{SIMULATED_PREFIX}Two-medium cut over {result.n_boundaries} random boundaries "
        f"(McNemar p = {result.paired_p_value:.2g})"
    )
    return _layout(figure, title, 420, showlegend=False)
