"""Rotations on SO(3): exponential and logarithmic maps (4.2-4.4) and quaternion edges.

Inside the robot package every orientation is a rotation matrix ``R`` of shape ``(..., 3, 3)``
and every angular quantity a world-frame rotation vector of shape ``(..., 3)``. Quaternions
appear only at the edges (file and tracker input/output) and always in scipy's scalar-last
``(x, y, z, w)`` order.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

_SMALL_ANGLE = 1e-4


def skew(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix ``[w]`` with ``[w] v = w x v``.

    Parameters
    ----------
    w : ndarray, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    w = np.asarray(w, dtype=float)
    zero = np.zeros(w.shape[:-1])
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    return np.stack(
        [
            np.stack([zero, -z, y], axis=-1),
            np.stack([z, zero, -x], axis=-1),
            np.stack([-y, x, zero], axis=-1),
        ],
        axis=-2,
    )


def exp_map(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues' formula ``exp([w]) = I + sin(t)/t [w] + (1 - cos(t))/t^2 [w]^2`` (4.3).

    Parameters
    ----------
    rotvec : ndarray, shape (..., 3)
        Rotation vectors ``w`` (axis times angle ``t = |w|``, radians).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Rotation matrices; a Taylor series replaces the ratios for ``t < 1e-4``.
    """
    rotvec = np.asarray(rotvec, dtype=float)
    if rotvec.shape == (3,):
        return _exp_single(*rotvec.tolist())
    theta = np.linalg.norm(rotvec, axis=-1)[..., None, None]
    small = theta < _SMALL_ANGLE
    safe = np.where(small, 1.0, theta)
    t2 = theta**2
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    k = skew(rotvec)
    return np.eye(3) + a * k + b * (k @ k)


def log_map(rotation: np.ndarray) -> np.ndarray:
    """Logarithmic map ``log(R) = t n`` of (4.4), accurate at all angles including near pi.

    The angle is ``atan2(|s|, (tr R - 1) / 2)`` with ``s`` the axial vector of the skew part,
    which is accurate near 0 and near pi where the arccos of (4.4) is not. For angles above pi/2
    the axis comes from the symmetric part ``(R + R^T)/2 - cos(t) I = (1 - cos t) n n^T`` and
    takes its sign from ``s``; below, ``n = s / sin(t)`` as in (4.4).

    Parameters
    ----------
    rotation : ndarray, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 3)
        Rotation vectors with angle in ``[0, pi]``.
    """
    rotation = np.asarray(rotation, dtype=float)
    if rotation.shape == (3, 3):
        return _log_single(rotation.tolist())
    s = 0.5 * np.stack(
        [
            rotation[..., 2, 1] - rotation[..., 1, 2],
            rotation[..., 0, 2] - rotation[..., 2, 0],
            rotation[..., 1, 0] - rotation[..., 0, 1],
        ],
        axis=-1,
    )
    cos = np.clip(0.5 * (np.trace(rotation, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
    sin = np.linalg.norm(s, axis=-1)
    theta = np.arctan2(sin, cos)

    small = theta < _SMALL_ANGLE
    ratio = np.where(small, 1.0 + theta**2 / 6.0, theta / np.where(sin > 0.0, sin, 1.0))
    near_axis = ratio[..., None] * s

    symmetric = 0.5 * (rotation + np.swapaxes(rotation, -1, -2)) - cos[..., None, None] * np.eye(3)
    diagonal = np.diagonal(symmetric, axis1=-2, axis2=-1)
    column = np.argmax(diagonal, axis=-1)
    picked = np.take_along_axis(symmetric, column[..., None, None], axis=-1)[..., 0]
    pivot = np.take_along_axis(diagonal, column[..., None], axis=-1)
    axis = picked / np.sqrt(np.maximum(pivot * (1.0 - cos[..., None]), np.finfo(float).tiny))
    sign = np.where(np.sum(axis * s, axis=-1) < 0.0, -1.0, 1.0)
    far_axis = (sign * theta)[..., None] * axis

    return np.where((cos < 0.0)[..., None], far_axis, near_axis)


def _exp_single(x: float, y: float, z: float) -> np.ndarray:
    """:func:`exp_map` of one rotation vector on Python floats (the per-step hot path).

    Uses ``[w]^2 = w w^T - t^2 I``, so ``R = cos(t) I + a [w] + b w w^T``.
    """
    t2 = x * x + y * y + z * z
    theta = math.sqrt(t2)
    if theta < _SMALL_ANGLE:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / t2
    c = 1.0 - b * t2
    return np.array(
        [
            [c + b * x * x, b * x * y - a * z, b * x * z + a * y],
            [b * x * y + a * z, c + b * y * y, b * y * z - a * x],
            [b * x * z - a * y, b * y * z + a * x, c + b * z * z],
        ]
    )


def _log_single(r: list[list[float]]) -> np.ndarray:
    """:func:`log_map` of one rotation matrix (given as nested lists) on Python floats."""
    sx = 0.5 * (r[2][1] - r[1][2])
    sy = 0.5 * (r[0][2] - r[2][0])
    sz = 0.5 * (r[1][0] - r[0][1])
    cos = min(1.0, max(-1.0, 0.5 * (r[0][0] + r[1][1] + r[2][2] - 1.0)))
    sin = math.sqrt(sx * sx + sy * sy + sz * sz)
    theta = math.atan2(sin, cos)
    if cos >= 0.0:
        ratio = 1.0 + theta * theta / 6.0 if theta < _SMALL_ANGLE else theta / sin
        return np.array([ratio * sx, ratio * sy, ratio * sz])
    diagonal = [r[i][i] - cos for i in range(3)]
    j = max(range(3), key=diagonal.__getitem__)
    column = [0.5 * (r[i][j] + r[j][i]) - (cos if i == j else 0.0) for i in range(3)]
    norm = math.sqrt(diagonal[j] * (1.0 - cos))
    sign = -1.0 if column[0] * sx + column[1] * sy + column[2] * sz < 0.0 else 1.0
    scale = sign * theta / norm
    return np.array([scale * column[0], scale * column[1], scale * column[2]])


def quaternions_to_matrices(quaternions_xyzw: np.ndarray) -> np.ndarray:
    """Scalar-last unit quaternions to rotation matrices (input edge).

    Parameters
    ----------
    quaternions_xyzw : ndarray, shape (n, 4)

    Returns
    -------
    ndarray, shape (n, 3, 3)
    """
    return Rotation.from_quat(np.asarray(quaternions_xyzw, dtype=float)).as_matrix()


def matrices_to_quaternions(rotations: np.ndarray) -> np.ndarray:
    """Rotation matrices to scalar-last unit quaternions with ``w >= 0`` (output edge).

    Parameters
    ----------
    rotations : ndarray, shape (n, 3, 3)

    Returns
    -------
    ndarray, shape (n, 4)
    """
    return Rotation.from_matrix(np.asarray(rotations, dtype=float)).as_quat(canonical=True)


def euler_xyz_to_matrices(angles: np.ndarray) -> np.ndarray:
    """Extrinsic x-y-z (roll, pitch, yaw) Euler angles to matrices, ``R = Rz Ry Rx``.

    This is the convention of the orientation plots in chapter 4 (Fig. 4.5).

    Parameters
    ----------
    angles : ndarray, shape (n, 3)
        Roll, pitch, yaw in radians.

    Returns
    -------
    ndarray, shape (n, 3, 3)
    """
    return Rotation.from_euler("xyz", np.asarray(angles, dtype=float)).as_matrix()


def matrices_to_euler_xyz(rotations: np.ndarray) -> np.ndarray:
    """Rotation matrices to extrinsic x-y-z (roll, pitch, yaw) angles, shape (n, 3)."""
    return Rotation.from_matrix(np.asarray(rotations, dtype=float)).as_euler("xyz")


def angular_velocity(rotations: np.ndarray, t: np.ndarray) -> np.ndarray:
    """World-frame angular velocity of an orientation trajectory, ``R_dot R^T = [w]``.

    Central differences on the manifold, ``w_k = log(R_{k+1} R_{k-1}^T) / (t_{k+1} - t_{k-1})``,
    and one-sided differences at both ends.

    Parameters
    ----------
    rotations : ndarray, shape (n, 3, 3)
    t : ndarray, shape (n,)
        Strictly increasing sample times in seconds, ``n >= 2``.

    Returns
    -------
    ndarray, shape (n, 3)
        Angular velocity in rad/s.
    """
    rotations = np.asarray(rotations, dtype=float)
    t = np.asarray(t, dtype=float)
    ahead = np.concatenate([rotations[1:], rotations[-1:]])
    behind = np.concatenate([rotations[:1], rotations[:-1]])
    t_ahead = np.concatenate([t[1:], t[-1:]])
    t_behind = np.concatenate([t[:1], t[:-1]])
    increments = log_map(ahead @ np.swapaxes(behind, -1, -2))
    return increments / (t_ahead - t_behind)[:, None]


def geodesic_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle of ``a b^T`` in radians, shape (...)."""
    return np.linalg.norm(log_map(np.asarray(a) @ np.swapaxes(np.asarray(b), -1, -2)), axis=-1)
