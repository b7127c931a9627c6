"""Issue 21 row 4: text from data reaches plotly as plain text, never as a link or markup
(plotly.js renders <a href>, <b>, <span style>, ... in every text of a figure)."""

from __future__ import annotations

import re
from typing import Any

import plotly.graph_objects as go
from tests.views.test_cohort import _points

from forceskill.analysis.features import FEATURE_NAMES
from forceskill.views import cohort, style, subject

HOSTILE = '<a href="https://evil.example/">x</a>'
SHOWN = '&lt;a href="https://evil.example/"&gt;x&lt;/a&gt;'  # what plotly shows as HOSTILE
# A tag plotly.js would render: anything in <...> but the views' own line breaks and, in a
# hover template, its secondary box.
TAG = re.compile(r"<(?!br>|/?extra>)[^<>]*>")


def strings(value: Any) -> list[str]:
    if isinstance(value, str):
        return [value]
    if isinstance(value, dict):
        return [s for item in value.values() for s in strings(item)]
    if isinstance(value, list):
        return [s for item in value for s in strings(item)]
    return []


def tags(figure: dict[str, Any]) -> list[str]:
    return [tag for s in strings(figure) for tag in TAG.findall(s)]


def test_every_string_of_a_figure_reaches_plotly_as_plain_text():
    fig = go.Figure(
        go.Bar(
            x=[HOSTILE, "T2"],
            y=[1.0, 2.0],
            name=HOSTILE,
            text=[HOSTILE, "b & c"],
            hovertext=HOSTILE,
            customdata=[[HOSTILE], ["T2"]],
            hovertemplate="%{x}: %{y}\n%{customdata[0]}<extra>" + HOSTILE + "</extra>",
        )
    )
    fig.update_layout(
        title={"text": HOSTILE},
        xaxis={"title": {"text": HOSTILE}, "ticktext": [HOSTILE], "tickvals": [0]},
        annotations=[{"text": "first line\n" + HOSTILE, "x": 0, "y": 0}],
    )
    figure = style.to_dict(fig)
    assert tags(figure) == []
    bar, layout = figure["data"][0], figure["layout"]
    assert bar["x"] == [SHOWN, "T2"] and bar["name"] == SHOWN and bar["hovertext"] == SHOWN
    assert bar["text"] == [SHOWN, "b &amp; c"] and bar["customdata"][0] == [SHOWN]
    assert bar["hovertemplate"] == f"%{{x}}: %{{y}}<br>%{{customdata[0]}}<extra>{SHOWN}</extra>"
    assert layout["title"]["text"] == SHOWN and layout["xaxis"]["ticktext"] == [SHOWN]
    assert layout["annotations"][0]["text"] == f"first line<br>{SHOWN}"


def test_subject_figures_show_a_trial_label_as_text():
    features = {n: [0.1, 0.2] for n in FEATURE_NAMES}
    curve = subject.learning_curve_figure(
        [HOSTILE, "T2"], features, {}, title="t", y_title="feature (1)"
    )
    first = {n: 0.1 for n in FEATURE_NAMES}
    compared = subject.first_latest_features_figure(HOSTILE, first, "T2", first, {})
    profiles = subject.first_latest_profiles_figure(
        HOSTILE, [[0.0, 1.0, 0.5]], "T2", [[0.0, 1.0, 0.5]], 0.01
    )
    for figure in (curve, compared, profiles):
        assert tags(figure) == []
        assert any(SHOWN in s for s in strings(figure))
    assert curve["data"][0]["x"] == [SHOWN, "T2"]


def test_cohort_plane_shows_a_trial_label_as_text():
    points = [p | {"coordinates": p["principal_components"]} for p in _points()]
    points[0]["label"] = HOSTILE
    figure = cohort.plane_figure(
        points, "pc1", "pc2", title="t", x_title="PC1 (sd)", y_title="PC2 (sd)"
    )
    assert tags(figure) == []
    labels = [c for t in figure["data"] if t.get("meta") == "trials" for c in t["customdata"]]
    assert SHOWN in labels
