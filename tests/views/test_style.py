"""The shared figure helpers: plain JSON out of plotly, NaN-aware envelopes."""

from __future__ import annotations

import json

import numpy as np
import plotly.graph_objects as go

from forceskill.views import style


def test_figure_json_holds_plain_lists_and_null_for_nan():
    fig = go.Figure(go.Heatmap(z=np.array([[1.0, np.nan], [3.0, 4.0]]), x=np.arange(2.0)))
    data = style.to_dict(fig)["data"][0]
    assert data["z"] == [[1.0, None], [3.0, 4.0]]
    assert data["x"] == [0.0, 1.0]


def test_mean_sd_ignore_padding():
    profiles = style.as_profiles([[1.0, 3.0, 5.0], [3.0, 5.0]])
    mean, sd = style.mean_sd(profiles)
    np.testing.assert_allclose(mean, [2.0, 4.0, 5.0])
    np.testing.assert_allclose(sd, [1.0, 1.0, 0.0])


def test_palette_is_okabe_ito():
    assert style.SEQUENCE[:4] == ("#0072B2", "#E69F00", "#009E73", "#D55E00")
    assert style.rgba(style.BLUE, 0.5) == "rgba(0,114,178,0.5)"


def test_figure_json_is_strict_json():
    fig = go.Figure(go.Scatter(x=[0.0, 1.0], y=[np.float64("nan"), np.int64(3)]))
    data = style.to_dict(fig)
    assert data["data"][0]["y"] == [None, 3]
    json.dumps(data, allow_nan=False)
