"""Tests of the SIMULATED phantom."""

from __future__ import annotations

import numpy as np
import pytest

from forceskill.robot.phantom import (
    FITTED,
    FOOT_SHARE,
    LEAD_SAMPLES,
    MIN_SAMPLES,
    ONSET_SHARE,
    SAMPLE_RATE_HZ,
    SIMULATED_LABEL,
    PhantomParameters,
    onset_start,
    simulate_excision,
    simulate_trial,
)
from forceskill.robot.sawing import (
    PoseTrajectory,
    SawingModel,
    TrajectoryError,
    elliptical_arc,
    make_demonstrations,
)


@pytest.fixture(scope="module")
def model() -> SawingModel:
    return SawingModel().fit(make_demonstrations(random_state=0))


def test_output_is_labelled_simulated_newtons_at_30_hz(model: SawingModel) -> None:
    result = simulate_excision(model.generate(5.0, elliptical_arc(), 0), 0)
    assert result.simulated is True
    assert "SIMULATED" in result.label and result.label == SIMULATED_LABEL
    assert len(result.force) >= MIN_SAMPLES
    np.testing.assert_allclose(np.diff(result.t), 1 / SAMPLE_RATE_HZ)
    assert 0.05 < result.force[30:].mean() < 5.0  # newtons, the scale of the reference cohort


def test_same_seed_same_profile_different_seed_different_profile(model: SawingModel) -> None:
    trajectory = model.generate(3.0, elliptical_arc(), 0)
    first = simulate_excision(trajectory, 11).force
    np.testing.assert_array_equal(first, simulate_excision(trajectory, 11).force)
    assert not np.array_equal(first, simulate_excision(trajectory, 12).force)
    trial = simulate_trial([trajectory] * 3, random_state=5)
    assert trial.shape == (3, MIN_SAMPLES)
    np.testing.assert_array_equal(trial, simulate_trial([trajectory] * 3, random_state=5))
    assert not np.array_equal(trial[0], trial[1])  # incisions get independent seeds


def test_more_sawing_raises_the_slice_push_ratio_and_modulates_the_force(
    model: SawingModel,
) -> None:
    nominal = elliptical_arc()
    sawing = [simulate_excision(model.generate(1.0, nominal, s), s) for s in range(15)]
    smooth = [simulate_excision(model.generate(10.0, nominal, s), s) for s in range(15)]
    assert np.mean([r.slice_push_ratio.mean() for r in sawing]) > 2 * np.mean(
        [r.slice_push_ratio.mean() for r in smooth]
    )
    # each stroke presses and unloads the edge: the force swings more from sample to sample
    swing = {
        name: np.mean([np.std(np.diff(r.force[30:])) for r in runs])
        for name, runs in (("sawing", sawing), ("smooth", smooth))
    }
    assert swing["sawing"] > 1.5 * swing["smooth"]  # 1.9 times with the fitted phantom


def test_sinking_loads_and_rising_unloads_the_edge() -> None:
    """Drive push - g dz/dt (never negative) on an edge engaged as (depth / 8 mm) ** gamma."""
    quiet = PhantomParameters(
        retension_rate_hz=0, noise_n=0, slice_gain=0, indentation_gain=0.5, depth_exponent=0.5
    )
    t = np.arange(151) / SAMPLE_RATE_HZ
    bob = -4.0 + 2.0 * np.sin(2 * np.pi * t)
    push = PoseTrajectory(t=t, x=10.0 * t, y=0 * t, z=bob, pitch=0 * t + 45)
    result = simulate_excision(push, 0, quiet)
    dz_cm_s = np.gradient(bob, 1 / SAMPLE_RATE_HZ) * 0.1
    expected = quiet.cutting_gain * np.sqrt(-bob / 8.0) * np.maximum(1.0 - 0.5 * dz_cm_s, 0.0)
    np.testing.assert_allclose(result.cutting_velocity[1:-1], expected[1:-1], rtol=1e-9)


def test_default_parameters_are_the_fitted_ones() -> None:
    defaults = PhantomParameters()
    for name, value in FITTED.items():
        assert getattr(defaults, name) == value
    assert defaults.to_dict()["retension_drop"] == list(defaults.retension_drop)


def test_maxwell_step_response_without_events_or_noise() -> None:
    """A straight push at 1 cm/s, fully engaged: f(t) = eta v (1 - exp(-t E / eta)) (5.1)."""
    quiet = PhantomParameters(
        retension_rate_hz=0, noise_n=0, cutting_gain=1.0, reference_depth_mm=4.0
    )
    t = np.arange(151) / SAMPLE_RATE_HZ
    push = PoseTrajectory(t=t, x=10.0 * t, y=0 * t, z=np.full_like(t, -4.0), pitch=0 * t + 45)
    result = simulate_excision(push, 0, quiet)
    np.testing.assert_allclose(result.cutting_velocity[1:-1], 1.0)
    np.testing.assert_allclose(result.force, 0.5 * (1 - np.exp(-t / 0.5)), atol=1e-12)
    assert result.retension_times.size == 0


def test_bad_input_is_rejected(model: SawingModel) -> None:
    with pytest.raises(TrajectoryError, match="at least 4 s"):
        simulate_excision(elliptical_arc(duration_s=3.0), 0)
    with pytest.raises(TrajectoryError, match="PoseTrajectory"):
        simulate_excision(np.zeros((150, 5)), 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="damping_n_s_per_cm"):
        PhantomParameters(damping_n_s_per_cm=0.0)
    with pytest.raises(ValueError, match="fractions"):
        PhantomParameters(retension_drop=(0.2, 1.5))
    with pytest.raises(ValueError, match="indentation_gain"):
        PhantomParameters(indentation_gain=-1.0)
    with pytest.raises(ValueError, match="depth_exponent"):
        PhantomParameters(depth_exponent=0.0)
    with pytest.raises(TrajectoryError, match="at least one"):
        simulate_trial([])


def test_the_window_opens_at_the_foot_of_the_rise_like_a_recorded_incision() -> None:
    """The segmenter's rule in shares of the peak: lead-in before the foot of the onset's rise."""
    force = np.concatenate([np.zeros(20), [0.01, 0.02, 0.03], np.linspace(0.05, 1.0, 10)])
    force = np.concatenate([force, np.ones(150)])
    # a blip above the foot threshold before the rise is not the rise's foot
    force[5] = 0.05
    assert force[22] <= FOOT_SHARE < force[23] and force[23] <= ONSET_SHARE  # the foot: 23
    assert onset_start(force) == 23 - LEAD_SAMPLES
    late = np.concatenate([np.zeros(130), np.ones(100)])
    assert onset_start(late) == len(late) - MIN_SAMPLES  # never fewer than the window left
    assert onset_start(np.zeros(200)) == 0


def test_trial_profiles_are_onset_aligned(model: SawingModel) -> None:
    """Each profile is its excision's window from the foot's lead-in, not from the start."""
    trajectories = [model.generate(rho, elliptical_arc(), 3) for rho in (1.0, 4.0, 7.0)]
    seeds = np.random.SeedSequence(8).spawn(len(trajectories))
    whole = [
        simulate_excision(t, np.random.default_rng(seed)).force
        for t, seed in zip(trajectories, seeds, strict=True)
    ]
    trial = simulate_trial(trajectories, random_state=8)
    for profile, force in zip(trial, whole, strict=True):
        start = onset_start(force)
        assert start > 0  # the blade's slow sinking before the rise is cut away
        np.testing.assert_array_equal(profile, force[start : start + MIN_SAMPLES])
        peak = profile.max()
        onset = int(np.argmax(profile > ONSET_SHARE * peak))
        assert LEAD_SAMPLES <= onset < 40
        assert np.all(profile[:LEAD_SAMPLES] <= FOOT_SHARE * peak + 0.02)
