"""The plain-language reading of a fit and the descriptive metrics with units."""

from __future__ import annotations

import pytest

from forceskill.views.reading import coverage_reading, metric_rows, model_reading
from forceskill.views.style import FigureInputError

FIT = {
    "means": [0.2, 1.0],
    "stationary": [0.18, 0.82],
    "dwell_time_s": [0.4, 1.3],
    "transmat": [[0.9, 0.1], [0.025, 0.975]],
    "n_best": 8,
    "n_starts": 8,
}


def test_reading_states_time_at_upper_level_and_drop_interval():
    first, second, third, fourth = model_reading(FIT, damping=0.5, force_scale=10.0, unit="newton")
    assert "upper force level (about 5.00 N) 82 % of the time" in first
    assert "lower level (about 1.00 N) 18 %" in first
    assert second.startswith("Force drops on average every 1.3 s")
    assert "sudden drop is 2.5 %" in third and "sudden rise 10.0 %" in third
    assert fourth == "8 of 8 starts reached the best optimum (a stable fit)."


def test_reading_flags_unstable_fits_and_other_regime_counts():
    def stability(n_best: int) -> str:
        fit = FIT | {"n_best": n_best}
        return model_reading(fit, damping=0.5, force_scale=1.0, unit="normalised")[3]

    assert stability(4).endswith("(a stable fit).")
    assert "an unstable fit" in stability(3)
    with pytest.raises(FigureInputError, match="two-regime"):
        model_reading(FIT | {"means": [0.1, 0.5, 1.0]}, damping=0.5, force_scale=1, unit="newton")


def test_coverage_sentence():
    text = coverage_reading(
        {"band_coverage": 0.686, "range_coverage": 0.875, "mean_inside": 0.99, "n_synthetic": 200}
    )
    assert "cover 69 %" in text and "88 % of its min-max" in text and "(200 draws)" in text


def test_metric_units_follow_the_force_unit():
    metrics = {
        "mean_force": 3.0,
        "scaled_force": 0.5,
        "mean_abs_derivative": 2.0,
        "force_integral": 1.5,
    }
    rows = {r["name"]: r["unit"] for r in metric_rows(metrics, "newton")}
    assert rows == {
        "mean_force": "N",
        "scaled_force": "1",
        "mean_abs_derivative": "N/s",
        "force_integral": "N s",
    }
    assert metric_rows(metrics, "normalised")[0]["unit"] == "F_ref"
    with pytest.raises(FigureInputError):
        metric_rows(metrics, "kg")
