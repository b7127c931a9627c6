"""Discrete dynamic movement primitives (2.14-2.16).

The transformation system is used in its first-order (velocity) form, which is (2.14) with
``z = tau y_dot``::

    tau z_dot = alpha (beta (g - y) - z) + f(x),    tau y_dot = z,    tau x_dot = -alpha_s x

so that ``tau^2 y_ddot = alpha (beta (g - y) - tau y_dot) + f(x)``. With this form a rollout with
a new ``tau`` is the learned movement replayed ``tau_new / tau`` times slower, and a new goal or
start only adds the step response of the critically damped spring (for ``beta = alpha / 4``):
exactly the generalisation properties (2.14-2.16) promise. Integration is semi-implicit Euler
(velocity first, then position), the scheme of the thesis' reference implementation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

MIN_DEMONSTRATION_SAMPLES = 3


class DMPError(ValueError):
    """A DMP was given unusable data or settings."""


@dataclass(frozen=True)
class StepState:
    """What a coupling term sees at one integration step.

    Attributes
    ----------
    t : float
        Time of the current state, seconds.
    dt : float
        Step to the next state, seconds.
    position : ndarray, shape (d,)
    velocity : ndarray, shape (d,)
    acceleration : ndarray, shape (d,)
        Unconstrained acceleration the DMP would apply at this step.
    """

    t: float
    dt: float
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


Coupling = Callable[[StepState], np.ndarray]
"""A coupling term: step state in, additional acceleration of shape (d,) out."""


@dataclass(frozen=True)
class DMPRollout:
    """A rolled-out trajectory.

    Attributes
    ----------
    t : ndarray, shape (n,)
    position, velocity, acceleration : ndarray, shape (n, d)
        ``acceleration[k]`` is the acceleration applied from step ``k`` to ``k + 1``
        (the last row repeats the previous one).
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def canonical_phase(t: np.ndarray, tau: float, alpha_s: float) -> np.ndarray:
    """Phase ``x(t) = exp(-alpha_s t / tau)``, the exact solution of (2.16) with ``x(0) = 1``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Time since the start of the movement, seconds.

    Returns
    -------
    ndarray, shape (n,)
    """
    return np.exp(-alpha_s * np.asarray(t, dtype=float) / tau)


def basis_centres_and_widths(n_basis: int, alpha_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Centres ``c_i`` and widths ``h_i`` of the Gaussian basis ``Psi_i`` of (2.15).

    Centres are equally spaced in normalised time (``t / tau`` in [0, 1]), hence exponentially in
    phase; each width makes neighbouring Gaussians cross at ``exp(-1/4)`` of their peak.

    Returns
    -------
    centres, widths : ndarray, shape (n_basis,)
    """
    centres = canonical_phase(np.linspace(0.0, 1.0, n_basis), 1.0, alpha_s)
    spacing = np.abs(np.diff(centres))
    spacing = np.append(spacing, spacing[-1])
    return centres, 1.0 / spacing**2


def forcing_features(x: np.ndarray, centres: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Normalised, phase-weighted basis ``Psi_i(x) x / sum_j Psi_j(x)`` of (2.15).

    Parameters
    ----------
    x : ndarray, shape (n,)
    centres, widths : ndarray, shape (N,)

    Returns
    -------
    ndarray, shape (n, N)
        ``forcing_features(x) @ w`` is the forcing term ``f(x)``.
    """
    x = np.asarray(x, dtype=float)
    psi = np.exp(-widths * (x[:, None] - centres) ** 2)
    return psi * x[:, None] / np.maximum(psi.sum(axis=1, keepdims=True), np.finfo(float).tiny)


def forcing_targets(
    position: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    goal: np.ndarray,
    tau: float,
    alpha: float,
    beta: float,
) -> np.ndarray:
    """Forcing term that reproduces a demonstration, (2.14) solved for ``f``.

    ``f = tau^2 y_ddot - alpha (beta (g - y) - tau y_dot)``.

    Parameters
    ----------
    position, velocity, acceleration : ndarray, shape (n, d)
    goal : ndarray, shape (d,)

    Returns
    -------
    ndarray, shape (n, d)
    """
    return tau**2 * acceleration - alpha * (beta * (goal - position) - tau * velocity)


def ridge_weights(features: np.ndarray, targets: np.ndarray, regularization: float) -> np.ndarray:
    """Regularised least squares ``w = (Phi^T Phi + lambda I)^-1 Phi^T F``.

    Parameters
    ----------
    features : ndarray, shape (n, N)
    targets : ndarray, shape (n, d)

    Returns
    -------
    ndarray, shape (N, d)
    """
    gram = features.T @ features + regularization * np.eye(features.shape[1])
    return np.linalg.solve(gram, features.T @ targets)


def transformation_acceleration(
    position: np.ndarray,
    velocity: np.ndarray,
    goal: np.ndarray,
    forcing: np.ndarray,
    tau: float,
    alpha: float,
    beta: float,
) -> np.ndarray:
    """Unconstrained acceleration of (2.14), ``(alpha (beta (g - y) - tau y_dot) + f) / tau^2``."""
    return (alpha * (beta * (goal - position) - tau * velocity) + forcing) / tau**2


def validate_demonstration(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Check one demonstration and return it as float arrays ``(n,)`` and ``(n, d)``."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if t.ndim != 1 or y.ndim != 2 or y.shape[0] != t.shape[0]:
        raise DMPError(f"expected t of shape (n,) and y of shape (n, d), got {t.shape}, {y.shape}")
    if t.shape[0] < MIN_DEMONSTRATION_SAMPLES:
        raise DMPError(
            f"a demonstration needs at least {MIN_DEMONSTRATION_SAMPLES} samples, got {t.shape[0]}"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise DMPError("the demonstration contains NaN or infinite values")
    if np.any(np.diff(t) <= 0.0):
        raise DMPError("demonstration times must be strictly increasing")
    return t, y


class DiscreteDMP:
    """A multi-dimensional discrete DMP sharing one canonical system (2.14-2.16).

    Parameters
    ----------
    n_basis : int
        Number of Gaussian basis functions ``N`` in (2.15).
    alpha, beta : float
        Spring-damper gains ``alpha_z``, ``beta_z`` of (2.14); ``beta = alpha / 4`` is critical.
    alpha_s : float
        Decay rate of the canonical system (2.16).
    regularization : float
        Ridge penalty ``lambda`` of the weight fit.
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

    def _validate_settings(self) -> None:
        if self.n_basis < 2:
            raise DMPError(f"n_basis must be at least 2, got {self.n_basis}")
        for name in ("alpha", "beta", "alpha_s"):
            if not getattr(self, name) > 0.0:
                raise DMPError(f"{name} must be positive, got {getattr(self, name)}")
        if self.regularization < 0.0:
            raise DMPError(f"regularization must be non-negative, got {self.regularization}")

    def fit(
        self,
        demonstrations: Sequence[tuple[np.ndarray, np.ndarray]],
    ) -> DiscreteDMP:
        """Learn the forcing weights from one or several demonstrations.

        Each demonstration's duration is its ``tau`` and its last sample its goal; the forcing
        targets of all demonstrations are stacked into one ridge regression.

        Parameters
        ----------
        demonstrations : sequence of (t, y)
            ``t`` of shape (n_k,), ``y`` of shape (n_k, d); the same ``d`` for all.

        Returns
        -------
        self
        """
        self._validate_settings()
        if len(demonstrations) == 0:
            raise DMPError("fit needs at least one demonstration")
        self.centres_, self.widths_ = basis_centres_and_widths(self.n_basis, self.alpha_s)
        features, targets, starts, goals, taus, scaled_velocities = [], [], [], [], [], []
        for t_raw, y_raw in demonstrations:
            t, y = validate_demonstration(t_raw, y_raw)
            yd = np.gradient(y, t, axis=0, edge_order=2)
            ydd = np.gradient(yd, t, axis=0, edge_order=2)
            tau = t[-1] - t[0]
            phase = canonical_phase(t - t[0], tau, self.alpha_s)
            features.append(forcing_features(phase, self.centres_, self.widths_))
            targets.append(forcing_targets(y, yd, ydd, y[-1], tau, self.alpha, self.beta))
            starts.append(y[0])
            goals.append(y[-1])
            taus.append(tau)
            scaled_velocities.append(tau * yd[0])
        if len({g.shape for g in goals}) != 1:
            raise DMPError("all demonstrations must have the same number of dimensions")
        self.weights_ = ridge_weights(
            np.concatenate(features), np.concatenate(targets), self.regularization
        )
        self.start_ = np.mean(starts, axis=0)
        self.goal_ = np.mean(goals, axis=0)
        self.tau_ = float(np.mean(taus))
        self.scaled_start_velocity_ = np.mean(scaled_velocities, axis=0)
        return self

    def forcing(self, x: np.ndarray) -> np.ndarray:
        """Forcing term ``f(x)`` of (2.15), shape (n, d), for phases ``x`` of shape (n,)."""
        self._check_fitted()
        return forcing_features(x, self.centres_, self.widths_) @ self.weights_

    def _check_fitted(self) -> None:
        if not hasattr(self, "weights_"):
            raise DMPError("this DMP is not fitted yet; call fit first")

    def rollout(
        self,
        dt: float,
        start: np.ndarray | None = None,
        goal: np.ndarray | None = None,
        tau: float | None = None,
        duration: float | None = None,
        start_velocity: np.ndarray | None = None,
        coupling: Coupling | None = None,
    ) -> DMPRollout:
        """Integrate (2.14-2.16) from ``start`` towards ``goal``.

        Parameters
        ----------
        dt : float
            Integration step, seconds.
        start, goal : ndarray, shape (d,), optional
            Defaults are the demonstrated start and goal.
        tau : float, optional
            Temporal scaling; defaults to the demonstrated duration.
        duration : float, optional
            Length of the rollout in seconds; defaults to ``tau``.
        start_velocity : ndarray, shape (d,), optional
            Defaults to the demonstrated initial velocity rescaled to ``tau``.
        coupling : callable, optional
            Additional acceleration per step, see :data:`Coupling`.

        Returns
        -------
        DMPRollout
        """
        self._check_fitted()
        tau = self.tau_ if tau is None else float(tau)
        if not (dt > 0.0 and tau > 0.0):
            raise DMPError(f"dt and tau must be positive, got dt={dt}, tau={tau}")
        start = self.start_ if start is None else np.asarray(start, dtype=float)
        goal = self.goal_ if goal is None else np.asarray(goal, dtype=float)
        velocity = (
            self.scaled_start_velocity_ / tau
            if start_velocity is None
            else np.asarray(start_velocity, dtype=float)
        )
        n_steps = round((tau if duration is None else duration) / dt) + 1
        t = np.arange(n_steps) * dt
        forcing = self.forcing(canonical_phase(t, tau, self.alpha_s))
        position = np.empty((n_steps, start.shape[0]))
        velocities = np.empty_like(position)
        accelerations = np.zeros_like(position)
        position[0], velocities[0] = start, velocity
        for k in range(n_steps - 1):
            acc = transformation_acceleration(
                position[k], velocities[k], goal, forcing[k], tau, self.alpha, self.beta
            )
            if coupling is not None:
                acc = acc + coupling(StepState(t[k], dt, position[k], velocities[k], acc))
            accelerations[k] = acc
            velocities[k + 1] = velocities[k] + acc * dt
            position[k + 1] = position[k] + velocities[k + 1] * dt
        if n_steps > 1:
            accelerations[-1] = accelerations[-2]
        return DMPRollout(t, position, velocities, accelerations)
