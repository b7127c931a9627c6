"""The SIMULATED phantom against the thesis' chapter 6 (Figs. 6.4-6.6), at a small size."""

from __future__ import annotations

from typing import Any

import pytest

from forceskill.services.assessment.fitting import shipped_reference
from forceskill.services.errors import InvalidInput
from forceskill.services.robot import phantom_report

FIG_6_4_POSITIVE = ("smoothness", "consistency", "confidence", "energy")


@pytest.fixture(scope="module")
def report() -> dict[str, Any]:
    return phantom_report.phantom_report(shipped_reference(), size="small")


@pytest.mark.parametrize("mode", ["thesis", "forceskill"])
def test_small_report_reproduces_every_sign_of_fig_6_4(report: dict[str, Any], mode: str) -> None:
    """Smoothness, Consistency, Confidence, Energy rise with rho; Amplitude is not significant."""
    result = report["modes"][mode]
    assert result["trials"] == 21  # 7 rhos over [1, 7] x 3 phantom seeds, one trial each
    for name in FIG_6_4_POSITIVE:
        assert result["features"][name]["r"] > 0, name
        assert result["features"][name]["slope"] > 0, name  # the slope has r's sign
        assert result["checks"][f"{name}_sign"]
    amplitude = result["features"]["amplitude"]
    assert amplitude["p"] >= phantom_report.THESIS_SIGNIFICANCE
    assert result["checks"]["amplitude_not_significant"]


def test_report_puts_the_thesis_values_beside_the_simulated_ones(report: dict[str, Any]) -> None:
    assert report["simulated"] is True and "SIMULATED" in report["label"]
    assert report["thesis"]["correlations"]["consistency"] == 0.82
    assert report["phantom_parameters"]["indentation_gain"] > 0
    for result in report["modes"].values():
        for name, feature in result["features"].items():
            assert feature["thesis_r"] == phantom_report.THESIS_CORRELATIONS[name]
        for expert in result["experts"].values():
            assert len(expert["scores"]) == len(result["rhos"])
            assert expert["best_score"] == max(expert["scores"])


def test_forceskill_settings_are_significant(report: dict[str, Any]) -> None:
    """Fig. 6.4/6.6: every positive relationship is significant in forceskill settings."""
    result = report["modes"]["forceskill"]
    for name in FIG_6_4_POSITIVE:
        assert result["features"][name]["p"] < phantom_report.THESIS_SIGNIFICANCE, name


@pytest.mark.parametrize("mode", ["thesis", "forceskill"])
def test_smoothness_and_consistency_come_within_the_tolerance(
    report: dict[str, Any], mode: str
) -> None:
    """The two relationships the thesis reports first (r = 0.74, 0.82) are within 0.25."""
    checks = report["modes"][mode]["checks"]
    tolerance = phantom_report.TOLERANCE_R
    assert checks[f"smoothness_within_{tolerance}"] and checks[f"consistency_within_{tolerance}"]


@pytest.mark.parametrize("mode", ["thesis", "forceskill"])
def test_expert_optima_are_at_higher_rho_with_a_near_6(report: dict[str, Any], mode: str) -> None:
    """Fig. 6.5: scores best at higher rho, A's near 6 (B is not reproduced: see the docs)."""
    checks = report["modes"][mode]["checks"]
    for expert in "ACD":
        assert checks[f"expert_{expert}_higher_rho_better"], expert
    assert checks["expert_A_near_6"]


@pytest.mark.parametrize("mode", ["thesis", "forceskill"])
def test_each_r_and_check_says_how_firmly_the_seeds_support_it(
    report: dict[str, Any], mode: str
) -> None:
    """Seed resamples give an ordered interval around each r and a share for each check."""
    result = report["modes"][mode]
    assert result["interval_level"] == phantom_report.INTERVAL_LEVEL
    for name, feature in result["features"].items():
        low, high = feature["r_interval"]
        assert -1 <= low <= high <= 1, name
        assert low - 0.05 <= feature["r"] <= high + 0.05, name  # the resamples surround r
    assert set(result["check_support"]) == set(result["checks"])
    assert all(0 <= share <= 1 for share in result["check_support"].values())
    for name in FIG_6_4_POSITIVE:
        assert result["check_support"][f"{name}_sign"] > 0.5, name


def test_one_seed_has_no_interval_and_all_or_nothing_support() -> None:
    reference = shipped_reference()
    measurements = phantom_report.measure(reference, (1.0, 4.0, 7.0), (0,), "forceskill")
    result = phantom_report.report_of(measurements, reference)
    assert all(f["r_interval"] == [] for f in result["features"].values())
    assert {result["check_support"][k] for k in result["checks"]} <= {0.0, 1.0}
    assert all(result["check_support"][k] == float(ok) for k, ok in result["checks"].items())


def test_resampled_seeds_keep_each_seed_s_trials_together() -> None:
    """A resample picks whole seeds (all their rhos), the unit the common random numbers tie."""
    measurements = phantom_report.Measurements(
        "forceskill", (1.0, 2.0), (5, 6), (({"x": 1.0}, {"x": 2.0}), ({"x": 3.0}, {"x": 4.0}))
    )
    picked = measurements.of_seeds([1, 1])
    assert picked.seeds == (6, 6)
    assert picked.coordinates == (({"x": 2.0}, {"x": 2.0}), ({"x": 4.0}, {"x": 4.0}))


def test_sizes_and_modes_are_bounded() -> None:
    reference = shipped_reference()
    with pytest.raises(InvalidInput, match="size"):
        phantom_report.phantom_report(reference, size="huge")
    with pytest.raises(InvalidInput, match="phantom seeds"):
        phantom_report.phantom_report(reference, seeds=21)
    with pytest.raises(InvalidInput, match="settings mode"):
        phantom_report.phantom_report(reference, settings_modes=["paper"])
