"""Cartesian DMP: a position DMP (2.14-2.16) plus an orientation DMP on SO(3) (4.1-4.4).

The orientation system is (4.1) in the scaled-velocity form of Ude et al.::

    tau eta_dot = alpha (beta log(R_g R^T) - eta) + f_q(x),    tau R_dot = [eta] R

with ``eta = tau w`` and ``w`` the world-frame angular velocity. Each step advances the rotation
with the closed-form solution (4.2), ``R_{k+1} = exp([w_{k+1}] dt) R_k``, so the state never
leaves SO(3). Both systems share one canonical system (2.16).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from forceskill.robot import so3
from forceskill.robot.dmp import (
    DMPError,
    StepState,
    basis_centres_and_widths,
    canonical_phase,
    forcing_features,
    forcing_targets,
    ridge_weights,
    validate_demonstration,
)


@dataclass(frozen=True)
class CartesianStepState(StepState):
    """Step state of a Cartesian DMP, as seen by its hooks.

    The fields of :class:`StepState` describe the position part; in addition:

    Attributes
    ----------
    rotation : ndarray, shape (3, 3)
        Current orientation ``R_k``.
    angular_velocity : ndarray, shape (3,)
        Current world-frame angular velocity ``w_k``, rad/s.
    rotation_next : ndarray, shape (3, 3)
        Orientation ``R_{k+1}`` the orientation DMP (and any adjustment) moves to.
    """

    rotation: np.ndarray
    angular_velocity: np.ndarray
    rotation_next: np.ndarray


OrientationAdjustment = Callable[[CartesianStepState], np.ndarray]
"""Replaces the proposed ``rotation_next`` by another rotation matrix of shape (3, 3)."""

PositionCoupling = Callable[[CartesianStepState], np.ndarray]
"""Additional position acceleration of shape (3,) given the step state."""


@dataclass(frozen=True)
class CartesianRollout:
    """A rolled-out pose trajectory.

    Attributes
    ----------
    t : ndarray, shape (n,)
    position, velocity : ndarray, shape (n, 3)
    rotation : ndarray, shape (n, 3, 3)
    angular_velocity : ndarray, shape (n, 3)
        World frame, rad/s.
    coupling : ndarray, shape (n, 3)
        Position coupling acceleration applied from step ``k`` to ``k + 1`` (last row zero).
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    rotation: np.ndarray
    angular_velocity: np.ndarray
    coupling: np.ndarray


def orientation_forcing_targets(
    rotations: np.ndarray,
    angular_velocity: np.ndarray,
    angular_acceleration: np.ndarray,
    goal: np.ndarray,
    tau: float,
    alpha: float,
    beta: float,
) -> np.ndarray:
    """(4.1) solved for ``f_q``: ``tau^2 w_dot - alpha (beta log(R_g R^T) - tau w)``.

    Parameters
    ----------
    rotations : ndarray, shape (n, 3, 3)
    angular_velocity, angular_acceleration : ndarray, shape (n, 3)
    goal : ndarray, shape (3, 3)

    Returns
    -------
    ndarray, shape (n, 3)
    """
    error = so3.log_map(goal @ np.swapaxes(rotations, -1, -2))
    return tau**2 * angular_acceleration - alpha * (beta * error - tau * angular_velocity)


class CartesianDMP:
    """Position and orientation DMPs sharing a canonical system (2.14-2.16, 4.1-4.4).

    Parameters are those of :class:`~forceskill.robot.dmp.DiscreteDMP` and apply to both parts.
    Fitted attributes: ``position_weights_`` and ``orientation_weights_`` (N, 3), ``start_``,
    ``goal_`` (3,), ``start_rotation_``, ``goal_rotation_`` (3, 3), ``tau_``.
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

    def fit(
        self,
        t: np.ndarray,
        positions: np.ndarray,
        rotations: np.ndarray,
        start_velocity: np.ndarray | None = None,
    ) -> CartesianDMP:
        """Learn position and orientation forcing weights from one pose demonstration.

        Parameters
        ----------
        t : ndarray, shape (n,)
        positions : ndarray, shape (n, 3)
        rotations : ndarray, shape (n, 3, 3)
        start_velocity : ndarray, shape (3,), optional
            Replaces the first demonstrated velocity (used to enforce a constraint at t=0).

        Returns
        -------
        self
        """
        t, positions = validate_demonstration(t, positions)
        rotations = np.asarray(rotations, dtype=float)
        if positions.shape[1] != 3 or rotations.shape != (t.shape[0], 3, 3):
            raise DMPError(
                f"expected positions (n, 3) and rotations (n, 3, 3) for n={t.shape[0]}, "
                f"got {positions.shape} and {rotations.shape}"
            )
        velocity = np.gradient(positions, t, axis=0, edge_order=2)
        if start_velocity is not None:
            velocity[0] = start_velocity
        acceleration = np.gradient(velocity, t, axis=0, edge_order=2)
        tau = t[-1] - t[0]
        self.centres_, self.widths_ = basis_centres_and_widths(self.n_basis, self.alpha_s)
        features = forcing_features(
            canonical_phase(t - t[0], tau, self.alpha_s), self.centres_, self.widths_
        )
        self.position_weights_ = ridge_weights(
            features,
            forcing_targets(
                positions, velocity, acceleration, positions[-1], tau, self.alpha, self.beta
            ),
            self.regularization,
        )
        self.start_ = positions[0].copy()
        self.goal_ = positions[-1].copy()
        self.scaled_start_velocity_ = tau * velocity[0]

        omega = so3.angular_velocity(rotations, t)
        omega_dot = np.gradient(omega, t, axis=0, edge_order=2)
        self.orientation_weights_ = ridge_weights(
            features,
            orientation_forcing_targets(
                rotations, omega, omega_dot, rotations[-1], tau, self.alpha, self.beta
            ),
            self.regularization,
        )
        self.start_rotation_ = rotations[0].copy()
        self.goal_rotation_ = rotations[-1].copy()
        self.scaled_start_angular_velocity_ = tau * omega[0]
        self.tau_ = tau
        return self

    def _check_fitted(self) -> None:
        if not hasattr(self, "orientation_weights_"):
            raise DMPError("this Cartesian DMP is not fitted yet; call fit first")

    def rollout(
        self,
        dt: float,
        start: np.ndarray | None = None,
        goal: np.ndarray | None = None,
        start_rotation: np.ndarray | None = None,
        goal_rotation: np.ndarray | None = None,
        tau: float | None = None,
        duration: float | None = None,
        start_velocity: np.ndarray | None = None,
        position_coupling: PositionCoupling | None = None,
        orientation_adjustment: OrientationAdjustment | None = None,
    ) -> CartesianRollout:
        """Integrate position (2.14) and orientation (4.1) together.

        Each step first advances the orientation (4.2), then lets ``orientation_adjustment``
        replace the proposed next rotation (the angular velocity is recomputed from the
        adjusted increment, so the orientation DMP continues from the adjusted state), and
        finally advances the position with the unconstrained acceleration plus
        ``position_coupling``.

        Parameters
        ----------
        dt : float
            Integration step, seconds.
        start, goal : ndarray, shape (3,), optional
        start_rotation, goal_rotation : ndarray, shape (3, 3), optional
        tau : float, optional
            Temporal scaling; defaults to the demonstrated duration.
        duration : float, optional
            Length of the rollout in seconds; defaults to ``tau``.
        start_velocity : ndarray, shape (3,), optional
        position_coupling, orientation_adjustment : callable, optional

        Returns
        -------
        CartesianRollout
        """
        self._check_fitted()
        tau = self.tau_ if tau is None else float(tau)
        if not (dt > 0.0 and tau > 0.0):
            raise DMPError(f"dt and tau must be positive, got dt={dt}, tau={tau}")
        goal = self.goal_ if goal is None else np.asarray(goal, dtype=float)
        goal_rotation = self.goal_rotation_ if goal_rotation is None else goal_rotation
        n_steps = round((tau if duration is None else duration) / dt) + 1
        t = np.arange(n_steps) * dt
        features = forcing_features(
            canonical_phase(t, tau, self.alpha_s), self.centres_, self.widths_
        )
        # (2.14) and (4.1) divided by tau^2: acc = k (g - y) - d y_dot + f / tau^2; the angular
        # update w + dt acc is folded into w_next = (1 - dt d) w + dt k log(R_g R^T) + dt f / tau^2
        stiffness, damping = self.alpha * self.beta / tau**2, self.alpha / tau
        position_forcing = features @ self.position_weights_ / tau**2
        angular_increment = dt * (features @ self.orientation_weights_) / tau**2
        angular_decay, angular_gain = 1.0 - dt * damping, dt * stiffness

        position = np.empty((n_steps, 3))
        velocity = np.empty((n_steps, 3))
        rotation = np.empty((n_steps, 3, 3))
        omega = np.empty((n_steps, 3))
        coupling = np.zeros((n_steps, 3))
        p = self.start_ if start is None else np.asarray(start, dtype=float)
        v = (
            self.scaled_start_velocity_ / tau
            if start_velocity is None
            else np.asarray(start_velocity, dtype=float)
        )
        r = self.start_rotation_ if start_rotation is None else np.asarray(start_rotation)
        w = self.scaled_start_angular_velocity_ / tau
        position[0], velocity[0], rotation[0], omega[0] = p, v, r, w
        hooked = orientation_adjustment is not None or position_coupling is not None
        for k in range(n_steps - 1):
            error = so3.log_map(goal_rotation @ r.T)
            w_next = angular_decay * w + angular_gain * error + angular_increment[k]
            r_next = so3.exp_map(w_next * dt) @ r
            acc = stiffness * (goal - p) - damping * v + position_forcing[k]
            if hooked:
                state = CartesianStepState(t[k], dt, p, v, acc, r, w, r_next)
                if orientation_adjustment is not None:
                    r_next = orientation_adjustment(state)
                    w_next = so3.log_map(r_next @ r.T) / dt
                    state = CartesianStepState(t[k], dt, p, v, acc, r, w, r_next)
                if position_coupling is not None:
                    coupling[k] = push = position_coupling(state)
                    acc = acc + push
            v = v + acc * dt
            p = p + v * dt
            r, w = r_next, w_next
            position[k + 1], velocity[k + 1], rotation[k + 1], omega[k + 1] = p, v, r, w
        return CartesianRollout(t, position, velocity, rotation, omega, coupling)
