import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from forceskill.robot import so3


def _near_pi_rotvecs(rng: np.random.Generator, n: int) -> np.ndarray:
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return axes * (np.pi - 10.0 ** rng.uniform(-12, -1, n))[:, None]


@pytest.fixture
def rotations() -> np.ndarray:
    rng = np.random.default_rng(3)
    rotvecs = np.concatenate(
        [Rotation.random(500, random_state=4).as_rotvec(), _near_pi_rotvecs(rng, 300)]
    )
    return Rotation.from_rotvec(rotvecs).as_matrix()


def test_exp_of_log_is_identity_including_angles_near_pi(rotations):
    assert np.abs(so3.exp_map(so3.log_map(rotations)) - rotations).max() < 1e-12


def test_exact_pi_and_identity_round_trip():
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    for rotation in (Rotation.from_rotvec(np.pi * axis).as_matrix(), np.eye(3)):
        assert np.allclose(so3.exp_map(so3.log_map(rotation)), rotation, atol=1e-14)


def test_log_matches_scipy_rotation_vector(rotations):
    expected = Rotation.from_matrix(rotations).as_rotvec()
    ours = so3.log_map(rotations)
    angle = np.linalg.norm(expected, axis=1)
    inside = angle < np.pi - 1e-6  # at pi, w and -w are both valid logarithms
    assert np.abs(ours[inside] - expected[inside]).max() < 1e-10
    assert np.abs(np.linalg.norm(ours, axis=1) - angle).max() < 1e-10


def test_exp_matches_scipy_and_small_angles():
    rng = np.random.default_rng(5)
    rotvecs = np.concatenate([rng.normal(size=(200, 3)), rng.normal(size=(50, 3)) * 1e-7])
    assert np.abs(so3.exp_map(rotvecs) - Rotation.from_rotvec(rotvecs).as_matrix()).max() < 1e-14


def test_single_and_batched_paths_agree(rotations):
    batched = so3.log_map(rotations)
    single = np.array([so3.log_map(r) for r in rotations])
    assert np.abs(batched - single).max() < 1e-12
    assert np.abs(np.array([so3.exp_map(w) for w in batched]) - so3.exp_map(batched)).max() < 1e-14


def test_skew_is_the_cross_product():
    a, b = np.array([0.3, -1.2, 2.0]), np.array([1.0, 0.5, -0.7])
    assert np.allclose(so3.skew(a) @ b, np.cross(a, b))


def test_angular_velocity_of_a_constant_rotation_rate():
    t = np.linspace(0.0, 2.0, 201)
    omega = np.array([0.4, -0.2, 1.1])
    rotations = so3.exp_map(t[:, None] * omega) @ so3.exp_map(np.array([0.1, 0.2, 0.3]))
    assert np.allclose(so3.angular_velocity(rotations, t), omega, atol=1e-12)


def test_quaternion_edges_are_scalar_last():
    quaternion = np.array([[0.0, 0.0, np.sin(0.25), np.cos(0.25)]])
    rotation = so3.quaternions_to_matrices(quaternion)
    assert np.allclose(so3.log_map(rotation), [[0.0, 0.0, 0.5]])
    assert np.allclose(so3.matrices_to_quaternions(rotation), quaternion)
