"""The trial's force over trial time (t = sequence number / sample rate), with its events.

Each incision is drawn where it happened in the trial (from its first sample's sequence
number), so a video synchronised to the trial can move a cursor over it; the events (each
incision's start, peak and end, and each switch of its fitted velocity regime) are one marker
trace the report page makes clickable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import plotly.graph_objects as go

from forceskill.views.style import INK, SEQUENCE, base_layout, to_dict

EVENT_SYMBOLS = {
    "start": "triangle-right",
    "peak": "diamond",
    "end": "triangle-left",
    "switch": "circle-open",
}


@dataclass(frozen=True)
class PlacedIncision:
    """One incision at its place in the trial: first sample's time (s), rate (Hz), force (N),
    and where its fitted regime path switches: (sample, regime entered)."""

    index: int
    start_s: float
    sample_rate_hz: float
    force_n: np.ndarray
    switches: tuple[tuple[int, str], ...] = ()

    @classmethod
    def of(cls, placed: dict[str, Any]) -> PlacedIncision:
        """From a service's placed incision (``force_n`` a list)."""
        return cls(
            index=int(placed["index"]),
            start_s=float(placed["start_s"]),
            sample_rate_hz=float(placed["sample_rate_hz"]),
            force_n=np.asarray(placed["force_n"], dtype=float),
            switches=tuple((int(k), str(r)) for k, r in placed.get("switches", ())),
        )


def events(incisions: list[PlacedIncision]) -> list[dict[str, Any]]:
    """Each incision's start, peak, end and regime switches in trial time (s), in time order;
    each with the force (N) there and, for a switch, the regime entered."""
    found = []
    for incision in incisions:
        n = incision.force_n.size
        marks = [("start", 0, None), ("peak", int(np.argmax(incision.force_n)), None)]
        marks += [("switch", k, regime) for k, regime in incision.switches if 0 <= k < n]
        marks.append(("end", n - 1, None))
        for kind, sample, regime in marks:
            found.append(
                {
                    "kind": kind,
                    "incision": incision.index,
                    "t_s": incision.start_s + sample / incision.sample_rate_hz,
                    "force_n": float(incision.force_n[sample]),
                    "regime": regime,
                }
            )
    return sorted(found, key=lambda e: (e["t_s"], e["incision"]))


def _label(event: dict[str, Any]) -> str:
    """The hover text of an event: which incision, what happened."""
    what = f"enters regime {event['regime']}" if event["kind"] == "switch" else event["kind"]
    return f"incision {event['incision']} {what}"


def timeline_figure(incisions: list[PlacedIncision]) -> dict[str, Any]:
    """Plotly figure: force (N) over trial time (s) per incision, and the events as markers.

    The events trace is the last; its ``customdata`` holds each event's time (s).
    """
    figure = go.Figure()
    for k, incision in enumerate(incisions):
        t = incision.start_s + np.arange(incision.force_n.size) / incision.sample_rate_hz
        figure.add_trace(
            go.Scatter(
                x=t,
                y=incision.force_n,
                mode="lines",
                name=f"incision {incision.index}",
                line={"color": SEQUENCE[k % len(SEQUENCE)], "width": 1.5},
                hovertemplate="%{x:.2f} s · %{y:.2f} N<extra></extra>",
            )
        )
    marks = events(incisions)
    figure.add_trace(
        go.Scatter(
            x=[e["t_s"] for e in marks],
            y=[e["force_n"] for e in marks],
            mode="markers",
            name="events (click to see the video there)",
            marker={
                "color": INK,
                "size": 9,
                "symbol": [EVENT_SYMBOLS[e["kind"]] for e in marks],
            },
            customdata=[e["t_s"] for e in marks],
            text=[_label(e) for e in marks],
            hovertemplate="%{text} · %{x:.2f} s<extra></extra>",
        )
    )
    figure.update_layout(
        base_layout("Force over the trial", "trial time (s)", "force (N)", hovermode="closest")
    )
    return to_dict(figure)
