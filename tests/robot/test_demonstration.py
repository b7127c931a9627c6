import numpy as np
import pytest

from forceskill.robot import so3
from forceskill.robot.demonstration import (
    BladeTransform,
    DemonstrationError,
    PoseTrajectory,
    demonstration_constraint_violation,
    lowpass,
    prepare_demonstration,
    resample_uniform,
    select_segment,
    sensor_to_blade,
    subtract_origin,
)


def _trajectory(n: int = 240, rate: float = 120.0) -> PoseTrajectory:
    t = np.arange(n) / rate
    positions = np.column_stack([np.sin(t), np.cos(t), 0.1 * t]) + 0.3
    rotations = so3.exp_map(np.column_stack([0.2 * t, -0.1 * t, 0.5 * t]))
    return PoseTrajectory(t, positions, rotations)


def _quaternion_inputs(n: int = 32):
    t = np.arange(n) / 100.0
    quaternions = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return t, np.zeros((n, 3)), quaternions


def test_bad_input_errors_are_clear():
    t, positions, quaternions = _quaternion_inputs()
    with pytest.raises(DemonstrationError, match="NaN"):
        bad = positions.copy()
        bad[5, 1] = np.nan
        PoseTrajectory.from_quaternions(t, bad, quaternions)
    with pytest.raises(DemonstrationError, match="at least 16 samples"):
        PoseTrajectory.from_quaternions(t[:5], positions[:5], quaternions[:5])
    with pytest.raises(DemonstrationError, match=r"unit norm.*sample 3"):
        bad = quaternions.copy()
        bad[3] *= 2.0
        PoseTrajectory.from_quaternions(t, positions, bad)
    with pytest.raises(DemonstrationError, match=r"strictly increasing.*sample 8"):
        bad = t.copy()
        bad[8] = bad[6]
        PoseTrajectory.from_quaternions(bad, positions, quaternions)
    with pytest.raises(DemonstrationError, match="NaN"):
        bad = quaternions.copy()
        bad[2, 0] = np.nan
        PoseTrajectory.from_quaternions(t, positions, bad)
    with pytest.raises(DemonstrationError, match="rotation matrices"):
        PoseTrajectory(t, positions, np.tile(np.diag([1.0, 1.0, -1.0]), (len(t), 1, 1)))


def test_sensor_to_blade_composes_poses_4_20():
    trajectory = _trajectory()
    turn = so3.exp_map(np.array([0.0, 0.0, np.pi / 2]))
    blade = sensor_to_blade(trajectory, BladeTransform(turn, np.array([0.052, 0.0, 0.013])))
    expected = trajectory.positions + trajectory.rotations @ np.array([0.052, 0.0, 0.013])
    assert np.allclose(blade.positions, expected)
    assert np.allclose(blade.rotations, trajectory.rotations @ turn)
    default = sensor_to_blade(trajectory, BladeTransform())
    assert np.allclose(
        np.linalg.norm(default.positions - trajectory.positions, axis=1), np.hypot(0.052, 0.013)
    )


def test_segment_and_origin():
    trajectory = _trajectory()
    segment = select_segment(trajectory, 0.5, 1.5)
    assert segment.t[0] == 0.0
    assert segment.t[-1] == pytest.approx(1.0)
    assert np.allclose(subtract_origin(segment).positions[0], 0.0)
    with pytest.raises(DemonstrationError, match="segment"):
        select_segment(trajectory, 0.5, 0.51)


def test_lowpass_is_zero_phase_and_removes_noise():
    trajectory = _trajectory(n=1200)
    rng = np.random.default_rng(0)
    noisy = PoseTrajectory(
        trajectory.t,
        trajectory.positions + rng.normal(scale=0.01, size=trajectory.positions.shape),
        so3.exp_map(rng.normal(scale=0.01, size=(1200, 3))) @ trajectory.rotations,
    )
    filtered = lowpass(noisy)  # cut-off 120 / 25 = 4.8 Hz
    inner = slice(100, -100)
    # white noise keeps about sqrt(2 * 4.8 / 120) = 0.28 of its standard deviation
    position_error = (filtered.positions - trajectory.positions)[inner]
    assert np.sqrt(np.mean(position_error**2)) < 0.35 * 0.01
    angle_error = so3.geodesic_distance(filtered.rotations, trajectory.rotations)[inner]
    assert np.sqrt(np.mean(angle_error**2)) < 0.35 * np.sqrt(3) * 0.01
    # zero phase: a slow signal passes without lag
    clean = lowpass(trajectory)
    assert np.abs(clean.positions - trajectory.positions)[inner].max() < 1e-4


def test_irregular_sampling_is_resampled():
    rng = np.random.default_rng(1)
    t = np.cumsum(rng.uniform(0.005, 0.015, 300))
    rotations = so3.exp_map(np.column_stack([t, 0 * t, 0 * t]))
    trajectory = PoseTrajectory(t, np.column_stack([t, t, t]), rotations)
    uniform = resample_uniform(trajectory)
    assert np.allclose(np.diff(uniform.t), np.diff(uniform.t)[0])
    assert np.allclose(uniform.positions[:, 0], uniform.t)
    assert np.allclose(so3.log_map(uniform.rotations)[:, 0], uniform.t)
    assert np.allclose(lowpass(trajectory).t, uniform.t)


def test_constraint_violation_and_pipeline():
    t = np.arange(240) / 120.0
    positions = np.column_stack([t, 0.5 * t, 0 * t])
    rotations = np.tile(np.eye(3), (240, 1, 1))
    trajectory = PoseTrajectory(t, positions, rotations)
    assert np.allclose(demonstration_constraint_violation(trajectory), 0.5)
    prepared = prepare_demonstration(trajectory, BladeTransform(), segment=(0.5, 1.5))
    assert np.allclose(prepared.positions[0], 0.0, atol=1e-6)
    assert np.allclose(demonstration_constraint_violation(prepared)[10:-10], 0.5)
