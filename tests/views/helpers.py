"""Checks shared by the figure tests: plotted values and unit-bearing axis titles."""

from __future__ import annotations

import re
from typing import Any

# Axes of categories (features, experts, ICC forms) carry names, not units.
CATEGORY_TITLES = {"feature", "expert rater", "ICC form", "model parameter or feature"}
UNIT = re.compile(r"\(.+\)")


def plotted(figure: dict[str, Any]) -> int:
    """Non-null values plotted: x of scatters and histograms, box quartiles, grid cells."""
    count = 0
    for trace in figure["data"]:
        values = trace.get("x") or trace.get("q1") or trace.get("z") or []
        for value in values:
            if isinstance(value, list):
                count += sum(v is not None for v in value)
            elif value is not None:
                count += 1
    return count


def axis_titles(figure: dict[str, Any]) -> dict[str, str]:
    layout = figure["layout"]
    return {
        key: layout[key].get("title", {}).get("text", "")
        for key in layout
        if re.fullmatch(r"[xy]axis\d*", key)
    }


def assert_units_on_axes(figure: dict[str, Any]) -> None:
    """Every titled axis names its unit, and some x and some y axis are titled (subplot grids
    title only the bottom row and the left column)."""
    titles = axis_titles(figure)
    assert any(t for k, t in titles.items() if k.startswith("x")), "no x axis has a title"
    assert any(t for k, t in titles.items() if k.startswith("y")), "no y axis has a title"
    for key, title in titles.items():
        if title and title not in CATEGORY_TITLES:
            assert UNIT.search(title), f"{key} title {title!r} names no unit"
