"""The look shared by every figure: Okabe-Ito colours, fonts, margins, unit-bearing axes."""

from __future__ import annotations

import base64
import html
import math
from typing import Any

import numpy as np
import plotly.graph_objects as go

# Okabe & Ito (2008): distinguishable with every common colour-vision deficiency.
BLACK = "#000000"
ORANGE = "#E69F00"
SKY = "#56B4E9"
GREEN = "#009E73"
YELLOW = "#F0E442"
BLUE = "#0072B2"
VERMILLION = "#D55E00"
PURPLE = "#CC79A7"
GREY = "#8C96A0"
INK = "#1D232B"
SEQUENCE = (BLUE, ORANGE, GREEN, VERMILLION, SKY, PURPLE, YELLOW, BLACK)
ROLE_COLOURS = {"student": BLUE, "surgeon": GREEN, "other": PURPLE, "unlabelled": PURPLE}
SIDE_COLOURS = {"upper": BLUE, "lower": ORANGE}
# Expert scores 0-3, darkest (poorest) to lightest (best) as in thesis Fig. 5.8.
SCORE_COLOURS = {0: VERMILLION, 1: ORANGE, 2: SKY, 3: BLUE}
# Diverging blue - white - vermillion for signed correlations.
DIVERGING = [[0.0, BLUE], [0.5, "#F7F7F7"], [1.0, VERMILLION]]
SEQUENTIAL = [[0.0, "#2B1A05"], [0.35, VERMILLION], [0.7, ORANGE], [1.0, YELLOW]]

FONT = 'system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial, sans-serif'

FORCE_UNITS = {"newton": "force (N)", "normalised": "normalised force (F / F_ref, 1)"}
TIME_TITLE = "time from incision onset (s)"
FEATURE_UNIT = "standardised units"
SCORE_TITLE = "expert score (points, 0-3)"


class FigureInputError(ValueError):
    """Raised when a figure is asked for with data it cannot draw (empty, ragged, wrong unit)."""


def force_title(unit: str) -> str:
    """Axis title of a force in `unit` ("newton" or "normalised")."""
    if unit not in FORCE_UNITS:
        raise FigureInputError(f"unknown force unit {unit!r}; use 'newton' or 'normalised'")
    return FORCE_UNITS[unit]


def rgba(colour: str, alpha: float) -> str:
    """A ``#RRGGBB`` colour with transparency, as plotly's ``rgba()`` string."""
    red, green, blue = (int(colour[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({red},{green},{blue},{alpha})"


def axis(title: str, **extra: Any) -> dict[str, Any]:
    """An axis with a title (which carries the unit), light grid and no zero-line clutter."""
    return {
        "title": {"text": title},
        "gridcolor": "#E6EAEE",
        "zeroline": False,
        "linecolor": "#C5CCD3",
        "showline": True,
        "automargin": True,
    } | extra


def base_layout(title: str, x_title: str, y_title: str, **extra: Any) -> dict[str, Any]:
    """The shared layout: system font, white plot, legend on top, titled axes."""
    return {
        "title": {"text": title, "x": 0, "xanchor": "left", "font": {"size": 15}},
        "font": {"family": FONT, "size": 13, "color": INK},
        "paper_bgcolor": "#FFFFFF",
        "plot_bgcolor": "#FFFFFF",
        "margin": {"l": 64, "r": 24, "t": 56, "b": 56},
        "legend": {"orientation": "h", "y": -0.22, "x": 0, "yanchor": "top"},
        "hoverlabel": {"font": {"family": FONT}},
        "xaxis": axis(x_title),
        "yaxis": axis(y_title),
    } | extra


def style_subplot_axes(fig: go.Figure, x_title: str, y_title: str) -> None:
    """Give every axis of a subplot grid the shared style and its unit-bearing title."""
    fig.update_xaxes(**axis(x_title))
    fig.update_yaxes(**axis(y_title))


def _plain(value: Any) -> Any:
    """JSON-safe plain values: Plotly 6 stores numpy arrays as base64 typed arrays
    (``{"dtype", "bdata"}``), which become lists again; numpy scalars become Python numbers and
    NaN or infinity become None (null), so any client can read the figure."""
    if isinstance(value, dict):
        if "bdata" in value and "dtype" in value:
            array = np.frombuffer(base64.b64decode(value["bdata"]), dtype=value["dtype"])
            shape = value.get("shape")  # "rows, cols" (a string) or a sequence of ints
            if shape is not None:
                dims = shape.split(",") if isinstance(shape, str) else shape
                array = array.reshape(tuple(int(d) for d in dims))
            return _plain(array.tolist())
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, list | tuple):
        return [_plain(item) for item in value]
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    return value


# Plotly's template syntax: a hover template's secondary box (<extra>...</extra>).
TEMPLATE_KEYS = frozenset({"hovertemplate", "texttemplate"})
_TEMPLATE_TAGS = {"&lt;extra&gt;": "<extra>", "&lt;/extra&gt;": "</extra>"}


def plotly_text(value: str, *, template: bool = False) -> str:
    """`value` as plotly.js shows it literally: it renders a subset of HTML in every text
    (<a href>, <b>, <span style>, ...), so & < > become entities and text from data is never
    a link or markup; a newline, the one formatting the views write, becomes <br>. In a
    `template` plotly's own <extra> box stays (data in it is still only text)."""
    text = html.escape(value, quote=False).replace("\n", "<br>")
    if template:
        for escaped, tag in _TEMPLATE_TAGS.items():
            text = text.replace(escaped, tag)
    return text


def _neutral(value: Any, template: bool = False) -> Any:
    """Every string of a figure dict through :func:`plotly_text` (templates as templates)."""
    if isinstance(value, str):
        return plotly_text(value, template=template)
    if isinstance(value, dict):
        return {key: _neutral(item, key in TEMPLATE_KEYS) for key, item in value.items()}
    if isinstance(value, list):
        return [_neutral(item, template) for item in value]
    return value


def to_dict(fig: go.Figure) -> dict[str, Any]:
    """Plain JSON-safe figure dict: arrays become lists, NaN becomes null, and every string
    is plain text for plotly (:func:`plotly_text`), whatever data it came from."""
    return _neutral(_plain(fig.to_plotly_json()))


def as_profiles(profiles: Any, name: str = "profiles") -> np.ndarray:
    """Profiles of possibly unequal lengths as a NaN-padded float array, shape (n, max_len)."""
    rows = [np.asarray(p, dtype=float).ravel() for p in profiles]
    if not rows or max(len(r) for r in rows) < 2:
        raise FigureInputError(f"{name} need at least one profile of two or more samples")
    out = np.full((len(rows), max(len(r) for r in rows)), np.nan)
    for i, row in enumerate(rows):
        out[i, : len(row)] = row
    return out


def mean_sd(profiles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample mean and SD over profiles, ignoring padding; shapes (n_samples,)."""
    counts = np.sum(np.isfinite(profiles), axis=0)
    total = np.nansum(profiles, axis=0)
    mean = np.divide(total, counts, out=np.full(profiles.shape[1], np.nan), where=counts > 0)
    squares = np.nansum((profiles - mean) ** 2, axis=0)
    sd = np.sqrt(np.divide(squares, counts, out=np.zeros(profiles.shape[1]), where=counts > 0))
    return mean, sd


def band_traces(
    x: np.ndarray, mean: np.ndarray, sd: np.ndarray, colour: str, name: str, group: str
) -> list[go.Scatter]:
    """A mean line with a shaded mean +- SD band (two traces, band first)."""
    return [
        go.Scatter(
            x=np.concatenate([x, x[::-1]]),
            y=np.concatenate([mean + sd, (mean - sd)[::-1]]),
            fill="toself",
            fillcolor=rgba(colour, 0.18),
            line={"width": 0},
            hoverinfo="skip",
            name=f"{name} +- SD",
            legendgroup=group,
        ),
        go.Scatter(
            x=x,
            y=mean,
            mode="lines",
            line={"color": colour, "width": 3},
            name=name,
            legendgroup=group,
        ),
    ]
