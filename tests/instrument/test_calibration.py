"""Load-test calibration: recovery of a simulated unit, characterisation, storage, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forceskill.instrument.calibration import (
    STANDARD_GRAVITY,
    THESIS_MASSES_KG,
    Calibration,
    CalibrationError,
    LoadStep,
    LoadTest,
    LoadTestRecorder,
    fit_calibration,
    plan_load_test,
    simulate_load_test,
)


@pytest.mark.parametrize("seed", range(8))
def test_recovers_thesis_sensitivity_within_one_percent(seed: int) -> None:
    test = simulate_load_test(sensitivity=3752.0, offset=-12_000.0, seed=seed)
    calibration = fit_calibration(test, require_hysteresis=True)
    assert calibration.sensitivity_counts_per_n == pytest.approx(3752.0, rel=0.01)


@pytest.mark.parametrize(("sensitivity", "noise"), [(-2900.0, 0.0058), (5100.0, 0.004)])
def test_recovers_other_units_within_one_percent(sensitivity: float, noise: float) -> None:
    for seed in range(5):
        test = simulate_load_test(sensitivity=sensitivity, offset=4e6, noise=noise, seed=seed)
        fitted = fit_calibration(test).sensitivity_counts_per_n
        assert fitted == pytest.approx(sensitivity, rel=0.01)


def test_noise_free_test_gives_the_generating_characteristics() -> None:
    test = simulate_load_test(
        sensitivity=3752.0, offset=250.0, noise=0.0, hysteresis=0.039, nonlinearity=0.014
    )
    calibration = fit_calibration(test)
    report = calibration.report
    assert report is not None
    assert calibration.sensitivity_counts_per_n == pytest.approx(3752.0, rel=1e-9)
    assert calibration.offset_counts == pytest.approx(250.0, abs=1e-6)
    assert report.nonlinearity_pct_fs == pytest.approx(1.4, rel=1e-9)
    assert report.hysteresis_pct_fs == pytest.approx(3.9, rel=1e-9)
    assert report.accuracy_pct_fs == pytest.approx(0.0, abs=1e-9)
    assert report.full_scale_n == pytest.approx(9.80665)
    assert len(report.loads_n) == len(report.residuals_counts) == 10
    assert report.n_readings == 19 * 10


def test_accuracy_reflects_the_spread_of_repeated_readings() -> None:
    spreads = [
        fit_calibration(simulate_load_test(noise=0.0058, seed=seed)).report.accuracy_pct_fs
        for seed in range(5)
    ]
    # The largest of 19 sample standard deviations (n = 10) of a 0.58 % FS noise.
    assert all(0.58 < s < 0.58 * 2 for s in spreads)


def test_without_unloading_hysteresis_is_unknown() -> None:
    loading = LoadTest(simulate_load_test(seed=1).loading)
    assert fit_calibration(loading).report.hysteresis_pct_fs is None
    with pytest.raises(CalibrationError, match="hysteresis needs unloading"):
        fit_calibration(loading, require_hysteresis=True)


def test_counts_newtons_round_trip() -> None:
    calibration = Calibration(-3752.0, 1.5e6)
    newtons = np.array([[0.0, 1.0], [-2.5, 9.8]])
    counts = calibration.newtons_to_counts(newtons)
    assert counts.shape == newtons.shape
    assert counts[0, 1] == pytest.approx(1.5e6 - 3752.0)
    np.testing.assert_allclose(calibration.counts_to_newtons(counts), newtons)


def test_dictionary_round_trip_is_json_safe() -> None:
    calibration = fit_calibration(simulate_load_test(seed=3))
    text = json.dumps(calibration.to_dict())
    assert Calibration.from_dict(json.loads(text)) == calibration
    loading_only = fit_calibration(LoadTest(simulate_load_test(seed=3).loading))
    assert Calibration.from_dict(json.loads(json.dumps(loading_only.to_dict()))) == loading_only
    nominal = Calibration.nominal()
    assert Calibration.from_dict(nominal.to_dict()) == nominal
    assert nominal.report is None


@pytest.mark.parametrize(
    "data",
    [
        {"format": 99, "sensitivity_counts_per_n": 1.0, "offset_counts": 0.0, "report": None},
        {"format": 1, "offset_counts": 0.0, "report": None},
        {"format": 1, "sensitivity_counts_per_n": "x", "offset_counts": 0.0, "report": None},
        {"format": 1, "sensitivity_counts_per_n": 0.0, "offset_counts": 0.0, "report": None},
        {"format": 1, "sensitivity_counts_per_n": 1.0, "offset_counts": 0.0, "report": {}},
    ],
)
def test_malformed_dictionary_is_rejected(data: dict) -> None:
    with pytest.raises(CalibrationError):
        Calibration.from_dict(data)


def test_plan_loads_up_then_down() -> None:
    plan = plan_load_test([0.2, 0.1, 0.3], readings_per_step=4)
    assert [(p.mass_kg, p.direction) for p in plan] == [
        (0.1, "loading"),
        (0.2, "loading"),
        (0.3, "loading"),
        (0.2, "unloading"),
        (0.1, "unloading"),
    ]
    assert {p.readings_needed for p in plan} == {4}
    assert len(plan_load_test(unload=False)) == len(THESIS_MASSES_KG)


def test_recorder_collects_chunks_and_matches_a_direct_fit() -> None:
    simulated = simulate_load_test(seed=5, readings_per_step=6)
    recorder = LoadTestRecorder(plan_load_test(readings_per_step=6))
    for step in simulated.steps:
        current = recorder.current
        assert current is not None
        assert (current.mass_kg, current.direction) == (step.mass_kg, step.direction)
        assert recorder.record(step.readings[:4]) == 2
        assert recorder.record(np.concatenate([step.readings[4:], [9e9, 9e9]])) == 0
    assert recorder.complete
    assert recorder.current is None
    with pytest.raises(CalibrationError, match="already complete"):
        recorder.record([1.0])
    assert fit_calibration(recorder.load_test()) == fit_calibration(simulated)


def test_recorder_refuses_an_incomplete_test() -> None:
    recorder = LoadTestRecorder(plan_load_test())
    recorder.record(np.arange(10.0))
    with pytest.raises(CalibrationError, match="1 of 19 steps"):
        recorder.load_test()
    with pytest.raises(CalibrationError, match="finite"):
        recorder.record([np.nan])


def _step(mass: float, readings: list[float], direction: str = "loading") -> LoadStep:
    return LoadStep(mass, direction, np.array(readings))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: _step(0.1, [1.0, np.nan]), "non-finite"),
        (lambda: _step(0.1, [1.0]), "at least 2 repeated readings"),
        (lambda: _step(-0.1, [1.0, 2.0]), "mass must be"),
        (lambda: _step(0.1, [1.0, 2.0], "sideways"), "direction must be"),
        (lambda: LoadTest((_step(0.1, [1.0, 2.0], "unloading"),)), "needs loading steps"),
        (lambda: plan_load_test([0.5, 0.5]), "at least 2 distinct masses"),
        (lambda: plan_load_test(readings_per_step=1), "readings_per_step"),
        (lambda: simulate_load_test(masses=[0.1, 0.2]), "at least 3 distinct masses"),
        (lambda: simulate_load_test(noise=-1.0), "noise must be"),
        (lambda: Calibration(np.nan, 0.0), "sensitivity must be"),
    ],
)
def test_bad_input_gets_a_clear_error(build, message: str) -> None:
    with pytest.raises(CalibrationError, match=message):
        build()


def test_fit_needs_two_distinct_loads_and_a_slope() -> None:
    one_load = LoadTest((_step(0.1, [1.0, 2.0]), _step(0.1, [1.5, 2.5])))
    with pytest.raises(CalibrationError, match="2 distinct masses"):
        fit_calibration(one_load)
    flat = LoadTest((_step(0.1, [5.0, 5.0]), _step(0.2, [5.0, 5.0])))
    with pytest.raises(CalibrationError, match="sensitivity is zero"):
        fit_calibration(flat)


def test_load_is_mass_times_standard_gravity() -> None:
    assert _step(0.1, [0.0, 0.0]).load_n == pytest.approx(0.1 * STANDARD_GRAVITY)
