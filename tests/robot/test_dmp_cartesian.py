import numpy as np
import pytest

from forceskill.robot import so3
from forceskill.robot.cartesian_dmp import CartesianDMP
from forceskill.robot.dmp import DMPError


def _demo() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 1.0, 1001)
    positions = np.column_stack([t, np.sin(np.pi * t), 0.2 * t**2])
    angles = np.column_stack([0.8 * t, np.sin(np.pi * t), 2.5 * t**2])
    return t, positions, so3.euler_xyz_to_matrices(angles)


@pytest.fixture
def dmp() -> CartesianDMP:
    return CartesianDMP().fit(*_demo())


def test_reproduces_pose_demonstration(dmp):
    _, positions, rotations = _demo()
    rollout = dmp.rollout(0.001)
    assert np.sqrt(np.mean(np.sum((rollout.position - positions) ** 2, axis=1))) < 2e-3
    assert so3.geodesic_distance(rollout.rotation, rotations).max() < 5e-3


def test_orientations_stay_on_the_manifold(dmp):
    rotation = dmp.rollout(0.001, tau=3.0).rotation
    assert np.abs(rotation @ np.swapaxes(rotation, 1, 2) - np.eye(3)).max() < 1e-12
    assert np.allclose(np.linalg.det(rotation), 1.0)


def test_orientation_dmp_reaches_a_new_goal(dmp):
    goal = so3.exp_map(np.array([2.0, -1.0, 0.5]))
    start = so3.exp_map(np.array([0.0, 3.0, 0.0]))
    # (4.1) with the forcing term vanishing as the phase decays converges to R_g
    rollout = dmp.rollout(0.001, start_rotation=start, goal_rotation=goal, tau=1.0)
    assert so3.geodesic_distance(rollout.rotation[0], start) < 1e-12
    settled = dmp.rollout(0.001, start_rotation=start, goal_rotation=goal, duration=10.0)
    assert so3.geodesic_distance(settled.rotation[-1], goal) < 1e-3


def test_orientation_adjustment_hook_replaces_the_next_rotation(dmp):
    flat = dmp.rollout(0.001, orientation_adjustment=lambda state: state.rotation)
    assert np.allclose(flat.rotation, flat.rotation[0])
    assert np.allclose(flat.angular_velocity[1:], 0.0)


def test_shapes_are_checked():
    t, positions, rotations = _demo()
    with pytest.raises(DMPError, match="rotations"):
        CartesianDMP().fit(t, positions, rotations[:-1])
