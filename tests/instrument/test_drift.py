"""Tare and drift compensation: zeroing, tracking between incisions, warnings, streaming."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from forceskill.instrument.calibration import Calibration
from forceskill.instrument.drift import (
    LDC1612_MAX_CODE,
    DriftCompensator,
    DriftError,
    DriftSettings,
    compensate_drift,
)

FS = 30.0
CALIBRATION = Calibration(3752.0, 2.0e6)


def _trial(
    drift_n_per_s: float, seed: int = 0, offset_n: float = 0.7
) -> tuple[np.ndarray, np.ndarray]:
    """Counts of a 2-minute trial: 12 cuts of 3 N for 4 s every 9 s, with a linear drift."""
    t = np.arange(0.0, 120.0, 1 / FS)
    force = np.zeros_like(t)
    for k in range(12):
        start = 5.0 + 9.0 * k
        force[(t > start) & (t < start + 4.0)] = 3.0
    noise = np.random.default_rng(seed).normal(0.0, 0.02, t.size)
    counts = CALIBRATION.newtons_to_counts(force + offset_n + drift_n_per_s * t + noise)
    return counts, force


def test_tare_removes_the_offset_of_the_quiet_start() -> None:
    counts, force = _trial(drift_n_per_s=0.0, offset_n=1.3)
    result = compensate_drift(counts, CALIBRATION)
    assert result.newtons.shape == counts.shape
    assert np.abs(result.newtons - force).max() < 0.12  # 6 noise standard deviations
    assert result.baseline_n[int(FS)] == pytest.approx(1.3, abs=0.02)
    assert result.warnings == ()


@pytest.mark.parametrize("rate", [0.002, 0.005, 0.01, 0.015])
def test_drift_is_followed_between_incisions(rate: float) -> None:
    counts, force = _trial(drift_n_per_s=rate, seed=1)
    result = compensate_drift(counts, CALIBRATION, DriftSettings(max_drift_n=10.0))
    error = result.newtons - force
    uncompensated = CALIBRATION.counts_to_newtons(counts) - 0.7 - force
    assert np.abs(uncompensated).max() > 0.2
    assert np.abs(error).max() < 0.1 + rate * 9.0  # noise plus the drift of one 9 s cycle
    assert result.warnings == ()


def test_drift_too_fast_to_follow_says_so() -> None:
    counts, _ = _trial(drift_n_per_s=0.03, seed=1)
    result = compensate_drift(counts, CALIBRATION, DriftSettings(max_drift_n=10.0))
    assert "no_rest" in [w.kind for w in result.warnings]


def test_baseline_is_frozen_during_a_long_incision() -> None:
    force = np.concatenate([np.zeros(60), np.full(600, 3.0), np.zeros(60)])
    result = compensate_drift(CALIBRATION.newtons_to_counts(force), CALIBRATION)
    np.testing.assert_allclose(result.newtons, force, atol=1e-9)


def test_streaming_in_chunks_equals_one_pass() -> None:
    counts, _ = _trial(drift_n_per_s=0.01, seed=2)
    whole = compensate_drift(counts, CALIBRATION)
    compensator = DriftCompensator(CALIBRATION)
    edges = [0, 1, 7, 30, 31, 500, 1999, counts.size]
    parts = [compensator.push(counts[a:b]) for a, b in itertools.pairwise(edges)]
    np.testing.assert_array_equal(np.concatenate([p.newtons for p in parts]), whole.newtons)
    np.testing.assert_array_equal(np.concatenate([p.baseline_n for p in parts]), whole.baseline_n)
    one_pass = DriftCompensator(CALIBRATION)
    one_pass.push(counts)
    assert compensator.tare_n == one_pass.tare_n == pytest.approx(whole.baseline_n[29])
    assert compensator.drift_n == one_pass.drift_n
    assert compensator.baseline_n == pytest.approx(one_pass.tare_n + one_pass.drift_n)


def test_drift_beyond_the_bound_warns_once() -> None:
    counts, _ = _trial(drift_n_per_s=0.01, seed=3)
    result = compensate_drift(counts, CALIBRATION, DriftSettings(max_drift_n=0.5))
    kinds = [w.kind for w in result.warnings]
    assert kinds == ["drift"]
    warning = result.warnings[0]
    assert warning.value > 0.5
    assert 40 * FS < warning.sample_index < 70 * FS  # 0.5 N at 0.01 N/s is reached near 50 s


def test_a_busy_tare_window_warns() -> None:
    busy = np.concatenate([np.linspace(0.0, 2.0, 30), np.zeros(30)])
    result = compensate_drift(CALIBRATION.newtons_to_counts(busy), CALIBRATION)
    assert [w.kind for w in result.warnings][:1] == ["tare"]
    assert result.warnings[0].sample_index == 29


def test_force_limit_warns_once_per_excursion() -> None:
    force = np.concatenate([np.zeros(40), np.full(5, 20.0), np.zeros(5), np.full(5, 20.0)])
    result = compensate_drift(CALIBRATION.newtons_to_counts(force), CALIBRATION)
    saturations = [w for w in result.warnings if w.kind == "saturation"]
    assert [w.sample_index for w in saturations] == [40, 50]
    assert saturations[0].value == pytest.approx(20.0)


def test_counts_at_the_ldc1612_range_limit_warn() -> None:
    calibration = Calibration(1.0e7, 0.0)  # a huge sensitivity: 27 N at full range
    counts = np.concatenate([np.zeros(30), [LDC1612_MAX_CODE - 10.0]])
    settings = DriftSettings(force_limit_n=100.0)
    result = compensate_drift(counts, calibration, settings)
    assert [(w.kind, w.sample_index) for w in result.warnings] == [("saturation", 30)]
    codes = np.column_stack([np.full(31, 5e7), np.full(31, 6e7)])
    codes[10, 1] = 0.0
    flagged = compensate_drift(np.zeros(31), calibration, settings, channel_codes=codes)
    assert [(w.kind, w.sample_index, w.value) for w in flagged.warnings] == [
        ("saturation", 10, 0.0)
    ]


def test_force_that_never_rests_warns() -> None:
    force = np.concatenate([np.zeros(30), np.full(int(6 * FS), 2.0)])
    settings = DriftSettings(max_active_s=5.0)
    result = compensate_drift(CALIBRATION.newtons_to_counts(force), CALIBRATION, settings)
    assert [(w.kind, w.sample_index) for w in result.warnings] == [("no_rest", 30 + 150)]


def test_a_quiet_retare_replaces_the_baseline_after_its_window() -> None:
    compensator = DriftCompensator(CALIBRATION)
    compensator.push(CALIBRATION.newtons_to_counts(np.zeros(40)))
    compensator.retare()
    assert compensator.taring
    out = compensator.push(CALIBRATION.newtons_to_counts(np.full(40, 0.8)))
    assert compensator.tare_n == pytest.approx(0.8) and not compensator.taring
    # the window reads on the previous zero (as the trace showed it), then on the new one
    np.testing.assert_allclose(out.newtons[:30], 0.8, atol=1e-9)
    np.testing.assert_allclose(out.newtons[30:], 0.0, atol=1e-9)
    assert out.warnings == ()


@pytest.mark.parametrize(
    "window",
    [
        np.linspace(0.0, 4.0, 30),  # tared while the cut ramps up: not quiet
        np.full(30, 4.17),  # tared while the blade is held still on the pad: pressed
    ],
    ids=["moving", "pressed"],
)
def test_a_retare_under_load_keeps_the_previous_zero(window: np.ndarray) -> None:
    compensator = DriftCompensator(CALIBRATION)
    compensator.push(CALIBRATION.newtons_to_counts(np.zeros(40)))
    compensator.retare()
    out = compensator.push(CALIBRATION.newtons_to_counts(np.concatenate([window, np.zeros(30)])))
    assert compensator.tare_n == pytest.approx(0.0, abs=1e-9) and not compensator.taring
    np.testing.assert_allclose(out.newtons[:30], window, atol=1e-9)  # never zeroed
    np.testing.assert_allclose(out.newtons[30:], 0.0, atol=1e-9)  # rest still reads 0 N
    assert [(w.kind, w.sample_index) for w in out.warnings] == [("tare", 40 + 29)]
    assert "not applied" in out.warnings[0].message


def test_a_retare_during_the_first_window_restarts_it() -> None:
    compensator = DriftCompensator(CALIBRATION)
    compensator.push(CALIBRATION.newtons_to_counts(np.full(10, 2.0)))
    compensator.retare()
    assert compensator.tare_n is None
    out = compensator.push(CALIBRATION.newtons_to_counts(np.full(40, 0.8)))
    assert compensator.tare_n == pytest.approx(0.8)
    np.testing.assert_allclose(out.newtons, 0.0, atol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"sample_rate_hz": 0.0}, "sample_rate_hz"),
        ({"time_constant_s": -1.0}, "time_constant_s"),
        ({"rest_hold_s": np.nan}, "rest_hold_s"),
        ({"saturation_margin": 0.7}, "saturation_margin"),
    ],
)
def test_bad_settings_are_rejected(kwargs: dict, message: str) -> None:
    with pytest.raises(DriftError, match=message):
        DriftSettings(**kwargs)


def test_bad_samples_are_rejected() -> None:
    compensator = DriftCompensator(CALIBRATION)
    with pytest.raises(DriftError, match="NaN"):
        compensator.push([1.0, np.nan])
    with pytest.raises(DriftError, match="1-D"):
        compensator.push(np.zeros((2, 2)))
