"""Non-holonomic DMPs with the Udwadia-Kalaba constraint force (4.15-4.19, 4.21).

The blade may not move sideways: ``c^T p_dot = 0`` with ``c = R y_b`` (4.16). Three rollouts:

``regular``
    the Cartesian DMP alone; it reproduces the demonstration and any constraint violation in it.
``constrained``
    the UK force (4.18) is the position coupling term. It is applied to the constraint as
    discretised by the integrator, ``c_{k+1}^T v_{k+1} = 0``, i.e. (4.15) with
    ``A = dt c_{k+1}^T`` and ``b = -c_{k+1}^T v_k``; as ``dt -> 0`` this is (4.18) with
    ``b = -(R_dot y_b)^T p_dot``, and it keeps the residual at rounding level at every step
    instead of letting integration error accumulate.
``optimised``
    the orientation is adjusted each step so that ``f_con = 0``: the next blade frame is
    rotated by the smallest rotation that makes ``c_{k+1}`` orthogonal to the unconstrained
    velocity (closed form, :func:`align_blade_with_velocity`). The position then follows the
    position DMP untouched. ``solver="bfgs"`` solves the same problem the way the thesis does,
    minimising ``|f_con(w_dot)|`` over the angular acceleration with scipy's BFGS
    (``"bfgs-squared"``: its smooth square); these are the baselines of
    ``benchmarks/nonholonomic_dmp.py``.

Initial velocities are projected onto the blade's XZ plane (4.21), as UK requires a consistent
initial condition.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.optimize import minimize

from forceskill.robot import so3
from forceskill.robot.cartesian_dmp import CartesianDMP, CartesianRollout, CartesianStepState
from forceskill.robot.dmp import DMPError

logger = logging.getLogger(__name__)

RolloutMode = Literal["regular", "constrained", "optimised"]
OrientationSolver = Literal["analytic", "bfgs", "bfgs-squared"]
BfgsObjective = Literal["norm", "squared"]

MIN_ALIGNMENT_SPEED = 1e-12
"""Below this speed (m/s) the blade is not re-oriented; the UK force alone keeps c^T v = 0."""


def constraint_vector(rotation: np.ndarray) -> np.ndarray:
    """``c = R y_b``, the blade's lateral axis in the world frame, shape (..., 3)."""
    return np.asarray(rotation)[..., :, 1]


def constraint_residual(rotations: np.ndarray, velocities: np.ndarray) -> np.ndarray:
    """Lateral blade velocity ``c^T p_dot`` (4.16).

    Parameters
    ----------
    rotations : ndarray, shape (n, 3, 3)
    velocities : ndarray, shape (n, 3)

    Returns
    -------
    ndarray, shape (n,)
        In the units of the velocity (m/s); zero where the constraint holds.
    """
    return np.einsum("ni,ni->n", constraint_vector(rotations), velocities)


def udwadia_kalaba_force(
    constraint_matrix: np.ndarray,
    b: np.ndarray,
    force: np.ndarray,
    mass: np.ndarray | None = None,
) -> np.ndarray:
    """Constraint force ``M^1/2 (A M^-1/2)^+ (b - A M^-1 f_unc)`` (4.15).

    Parameters
    ----------
    constraint_matrix : ndarray, shape (m, n)
        ``A`` of the second-order constraint ``A sigma_ddot = b`` (4.9).
    b : ndarray, shape (m,)
    force : ndarray, shape (n,)
        Unconstrained force ``f_unc``; with ``M = I`` (the default) the acceleration.
    mass : ndarray, shape (n, n), optional
        Symmetric positive definite mass matrix ``M``.

    Returns
    -------
    ndarray, shape (n,)
    """
    a = np.atleast_2d(constraint_matrix)
    if mass is None:
        return np.linalg.pinv(a) @ (np.atleast_1d(b) - a @ force)
    eigenvalues, eigenvectors = np.linalg.eigh(mass)
    root = eigenvectors @ np.diag(np.sqrt(eigenvalues)) @ eigenvectors.T
    inverse_root = eigenvectors @ np.diag(1.0 / np.sqrt(eigenvalues)) @ eigenvectors.T
    acceleration = np.linalg.solve(mass, force)
    return root @ np.linalg.pinv(a @ inverse_root) @ (np.atleast_1d(b) - a @ acceleration)


def nonholonomic_force(
    rotation: np.ndarray,
    angular_velocity: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
) -> np.ndarray:
    """Continuous-time constraint force (4.18) for ``c = R y_b``.

    ``f_con = c^+ (b - c^T p_ddot)`` with ``b = -(R_dot y_b)^T p_dot = -(w x c)^T p_dot``.

    Parameters
    ----------
    rotation : ndarray, shape (3, 3)
    angular_velocity, velocity, acceleration : ndarray, shape (3,)

    Returns
    -------
    ndarray, shape (3,)
    """
    c = constraint_vector(rotation)
    b = -np.cross(angular_velocity, c) @ velocity
    return udwadia_kalaba_force(c[None, :], np.array([b]), acceleration)


def discrete_nonholonomic_force(
    rotation_next: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, dt: float
) -> np.ndarray:
    """UK force (4.15) that makes the next step satisfy ``c_{k+1}^T v_{k+1} = 0`` exactly.

    With ``v_{k+1} = v_k + dt (p_ddot + f_con)`` the discretised constraint reads
    ``A (p_ddot + f_con) = b`` with ``A = dt c_{k+1}^T`` and ``b = -c_{k+1}^T v_k``; this is the
    semi-implicit Euler form of (4.17) and tends to (4.18) as ``dt -> 0``.

    Parameters
    ----------
    rotation_next : ndarray, shape (3, 3)
    velocity, acceleration : ndarray, shape (3,)
        Current velocity ``v_k`` and unconstrained acceleration.
    dt : float

    Returns
    -------
    ndarray, shape (3,)
    """
    c = constraint_vector(rotation_next)
    # (4.15) with M = I and the single row A = dt c^T: A^+ = c / (dt |c|^2).
    cx, cy, cz = c.tolist()
    vx, vy, vz = velocity.tolist()
    ax, ay, az = acceleration.tolist()
    lateral = cx * (vx + dt * ax) + cy * (vy + dt * ay) + cz * (vz + dt * az)
    return c * (-lateral / (dt * (cx * cx + cy * cy + cz * cz)))


def project_onto_blade_plane(rotation: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """``P (P^T P)^-1 P^T v`` with ``P = [R x_b, R z_b]`` (4.21).

    Parameters
    ----------
    rotation : ndarray, shape (3, 3)
    velocity : ndarray, shape (3,)

    Returns
    -------
    ndarray, shape (3,)
    """
    plane = np.asarray(rotation)[:, [0, 2]]
    return plane @ np.linalg.solve(plane.T @ plane, plane.T @ velocity)


def align_blade_with_velocity(
    rotation: np.ndarray, velocity: np.ndarray, min_speed: float = MIN_ALIGNMENT_SPEED
) -> np.ndarray:
    """Closest rotation to ``rotation`` whose lateral axis is orthogonal to ``velocity``.

    Closed-form solution of the orientation problem ``f_con = 0``: with ``u = v / |v|`` and
    ``y = R y_b``, rotate ``y`` within the plane of ``y`` and ``u`` by ``asin(u^T y)`` onto the
    great circle orthogonal to ``u``. No rotation by a smaller angle can move ``y`` onto that
    circle, so this is the geodesically nearest feasible orientation.

    Parameters
    ----------
    rotation : ndarray, shape (3, 3)
    velocity : ndarray, shape (3,)
    min_speed : float
        Below this speed the rotation is returned unchanged (the direction is undefined).

    Returns
    -------
    ndarray, shape (3, 3)
    """
    vx, vy, vz = np.asarray(velocity, dtype=float).tolist()
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    if speed < min_speed:
        return rotation
    ux, uy, uz = vx / speed, vy / speed, vz / speed
    yx, yy, yz = constraint_vector(rotation).tolist()
    # Rotating y towards u by asin(u.y) about y x u brings it onto the circle u^T y = 0.
    ax, ay, az = yy * uz - yz * uy, yz * ux - yx * uz, yx * uy - yy * ux
    sin_angle = math.sqrt(ax * ax + ay * ay + az * az)
    if sin_angle == 0.0:
        logger.debug("blade moves exactly along its lateral axis; orientation left unchanged")
        return rotation
    angle = math.asin(min(1.0, max(-1.0, ux * yx + uy * yy + uz * yz)))
    scale = -angle / sin_angle
    return so3.exp_map(np.array([scale * ax, scale * ay, scale * az])) @ rotation


def bfgs_orientation_adjustment(
    state: CartesianStepState, objective: BfgsObjective = "norm"
) -> np.ndarray:
    """Baseline: solve ``f_con = 0`` for the orientation with scipy's BFGS.

    The unknown is this step's angular acceleration, started from the orientation DMP's own
    (the formulation of the thesis' reference code); the returned rotation is
    ``exp([w_k + dt w_dot] dt) R_k``. ``objective="norm"`` minimises the thesis' loss
    ``L(w) = |f_con(w)|_2`` (4.3.2), ``"squared"`` its smooth square ``|f_con|^2``.
    """
    dt = state.dt
    proposed = so3.log_map(state.rotation_next @ state.rotation.T) / dt
    start = (proposed - state.angular_velocity) / dt

    def rotation_for(angular_acceleration: np.ndarray) -> np.ndarray:
        omega = state.angular_velocity + dt * angular_acceleration
        return so3.exp_map(omega * dt) @ state.rotation

    def loss(angular_acceleration: np.ndarray) -> float:
        force = discrete_nonholonomic_force(
            rotation_for(angular_acceleration), state.velocity, state.acceleration, dt
        )
        squared = float(force @ force)
        return squared if objective == "squared" else math.sqrt(squared)

    result = minimize(loss, start, method="BFGS")
    return rotation_for(result.x)


@dataclass(frozen=True)
class NonholonomicRollout:
    """A rollout with its constraint diagnostics.

    Attributes
    ----------
    mode : str
    trajectory : CartesianRollout
    residual : ndarray, shape (n,)
        ``c^T p_dot`` at every step (4.16), m/s.
    constraint_force : ndarray, shape (n, 3)
        ``f_con`` applied from step ``k`` to ``k + 1``.
    """

    mode: str
    trajectory: CartesianRollout
    residual: np.ndarray
    constraint_force: np.ndarray


class NonholonomicDMP:
    """Cartesian DMP under the no-lateral-motion constraint of the blade (4.16-4.19).

    Parameters are those of :class:`~forceskill.robot.cartesian_dmp.CartesianDMP`.
    """

    def __init__(
        self,
        n_basis: int = 100,
        alpha: float = 25.0,
        beta: float = 6.25,
        alpha_s: float = 1.0,
        regularization: float = 1e-6,
    ) -> None:
        self.n_basis = n_basis
        self.alpha = alpha
        self.beta = beta
        self.alpha_s = alpha_s
        self.regularization = regularization

    def fit(self, t: np.ndarray, positions: np.ndarray, rotations: np.ndarray) -> NonholonomicDMP:
        """Fit the pose DMP with the initial velocity projected onto the blade plane (4.21).

        Parameters
        ----------
        t : ndarray, shape (n,)
        positions : ndarray, shape (n, 3)
        rotations : ndarray, shape (n, 3, 3)

        Returns
        -------
        self
        """
        t = np.asarray(t, dtype=float)
        positions = np.asarray(positions, dtype=float)
        rotations = np.asarray(rotations, dtype=float)
        if t.shape[0] < 3 or positions.shape != (t.shape[0], 3):
            raise DMPError(
                f"expected t (n >= 3,) and positions (n, 3), got {t.shape}, {positions.shape}"
            )
        initial_velocity = np.gradient(positions[:3], t[:3], axis=0, edge_order=2)[0]
        self.cartesian_dmp_ = CartesianDMP(
            self.n_basis, self.alpha, self.beta, self.alpha_s, self.regularization
        ).fit(
            t,
            positions,
            rotations,
            start_velocity=project_onto_blade_plane(rotations[0], initial_velocity),
        )
        return self

    def rollout(
        self,
        mode: RolloutMode = "optimised",
        dt: float = 0.001,
        start: np.ndarray | None = None,
        goal: np.ndarray | None = None,
        start_rotation: np.ndarray | None = None,
        goal_rotation: np.ndarray | None = None,
        tau: float | None = None,
        solver: OrientationSolver = "analytic",
    ) -> NonholonomicRollout:
        """Roll out in one of the three modes (see the module docstring).

        Parameters
        ----------
        mode : {"regular", "constrained", "optimised"}
        dt : float
            Integration step, seconds.
        start, goal : ndarray, shape (3,), optional
        start_rotation, goal_rotation : ndarray, shape (3, 3), optional
        tau : float, optional
        solver : {"analytic", "bfgs", "bfgs-squared"}
            How the optimised mode solves ``f_con = 0`` for the orientation: closed form, or
            BFGS on ``|f_con|`` (the thesis) or on ``|f_con|^2``.

        Returns
        -------
        NonholonomicRollout
        """
        if not hasattr(self, "cartesian_dmp_"):
            raise DMPError("this non-holonomic DMP is not fitted yet; call fit first")
        if mode not in ("regular", "constrained", "optimised"):
            raise DMPError(f"mode must be regular, constrained or optimised, got {mode!r}")
        if solver not in ("analytic", "bfgs", "bfgs-squared"):
            raise DMPError(f"solver must be analytic, bfgs or bfgs-squared, got {solver!r}")
        dmp = self.cartesian_dmp_
        tau_used = dmp.tau_ if tau is None else float(tau)
        rotation0 = dmp.start_rotation_ if start_rotation is None else np.asarray(start_rotation)
        velocity0 = project_onto_blade_plane(rotation0, dmp.scaled_start_velocity_ / tau_used)

        adjustment = None
        coupling = None
        if mode == "optimised":
            adjustment = {
                "analytic": _analytic_adjustment,
                "bfgs": bfgs_orientation_adjustment,
                "bfgs-squared": _squared_bfgs_adjustment,
            }[solver]
        if mode != "regular":
            coupling = _uk_coupling
        trajectory = dmp.rollout(
            dt,
            start=start,
            goal=goal,
            start_rotation=rotation0,
            goal_rotation=goal_rotation,
            tau=tau,
            start_velocity=velocity0 if mode != "regular" else None,
            position_coupling=coupling,
            orientation_adjustment=adjustment,
        )
        residual = constraint_residual(trajectory.rotation, trajectory.velocity)
        return NonholonomicRollout(mode, trajectory, residual, trajectory.coupling)


def _uk_coupling(state: CartesianStepState) -> np.ndarray:
    return discrete_nonholonomic_force(
        state.rotation_next, state.velocity, state.acceleration, state.dt
    )


def _squared_bfgs_adjustment(state: CartesianStepState) -> np.ndarray:
    return bfgs_orientation_adjustment(state, objective="squared")


def _analytic_adjustment(state: CartesianStepState) -> np.ndarray:
    unconstrained_velocity = state.velocity + state.dt * state.acceleration
    return align_blade_with_velocity(state.rotation_next, unconstrained_velocity)


def numerical_example(dt: float = 0.001) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Demonstration of the numerical example (4.4.1), which violates the constraint.

    ``x = sin^2(pi t)``, ``y = sin^3(pi t / 2)``, ``z = 0`` for ``t`` in [0, 1]; roll 0,
    pitch pi/4, yaw ``atan2(y, x)`` (the polar angle of the position, not its heading),
    extrinsic x-y-z Euler angles.

    Returns
    -------
    t : ndarray, shape (n,)
    positions : ndarray, shape (n, 3)
    rotations : ndarray, shape (n, 3, 3)
    """
    t = np.linspace(0.0, 1.0, round(1.0 / dt) + 1)
    x = np.sin(np.pi * t) ** 2
    y = np.sin(0.5 * np.pi * t) ** 3
    positions = np.stack([x, y, np.zeros_like(t)], axis=1)
    angles = np.stack([np.zeros_like(t), np.full_like(t, np.pi / 4), np.arctan2(y, x)], axis=1)
    return t, positions, so3.euler_xyz_to_matrices(angles)


def position_rmse(
    rollout_t: np.ndarray, rollout_positions: np.ndarray, t: np.ndarray, positions: np.ndarray
) -> float:
    """Root mean squared Euclidean distance to the demonstration at the rollout times.

    Parameters
    ----------
    rollout_t : ndarray, shape (m,)
    rollout_positions : ndarray, shape (m, 3)
    t : ndarray, shape (n,)
        Demonstration times, starting at the rollout's start.
    positions : ndarray, shape (n, 3)

    Returns
    -------
    float
        Same unit as the positions.
    """
    relative = np.asarray(t, dtype=float) - t[0]
    reference = np.stack(
        [np.interp(rollout_t, relative, positions[:, i]) for i in range(positions.shape[1])], axis=1
    )
    return float(np.sqrt(np.mean(np.sum((rollout_positions - reference) ** 2, axis=1))))
