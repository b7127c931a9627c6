"""The Maxwell body between scalpel force and the blade's virtual motion (thesis 5.1-5.5).

Cutting a viscoelastic phantom is approximated as a blade moving through a Maxwell body,
``eta * xdot = f + (eta / E) * fdot`` (5.1). Inverting it turns a measured force profile into a
"virtual" displacement (5.5) and velocity; the forward direction is the switching linear
dynamical system of 5.3-5.4 with state ``z = (g, x, 1)``, integrated by explicit Euler.

Notation: ``E`` is the spring constant (``stiffness``, N/cm), ``eta`` the damping coefficient
(``damping``, N s/cm), ``dt`` the sampling step (s). Arrays of profiles have shape
``(n_profiles, n_samples)``; a single profile may be passed as ``(n_samples,)``.

The discrete inverse below is the exact inverse of the Euler forward simulation, so
``simulate_force(virtual_velocity(f), ...)`` returns ``f`` up to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_STIFFNESS = 1.0  # E, N/cm (thesis 5.3.1)
DEFAULT_DAMPING = 0.5  # eta, N s/cm (thesis 5.3.1)


class MaxwellParameterError(ValueError):
    """Raised when Maxwell coefficients or the sampling step are not positive and finite."""


@dataclass(frozen=True)
class MaxwellSystem:
    """Constants of the Maxwell state-space form (5.3, 5.4) derived from ``E`` and ``eta``.

    ``alpha = -E/eta``, ``beta = 1``, ``gamma = -E**2/eta``, ``delta = E``; the defaults give
    -2, 1, -2, 1 as in the thesis.
    """

    stiffness: float = DEFAULT_STIFFNESS
    damping: float = DEFAULT_DAMPING

    def __post_init__(self) -> None:
        for name in ("stiffness", "damping"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise MaxwellParameterError(f"{name} must be positive and finite, got {value!r}")

    @property
    def alpha(self) -> float:
        return -self.stiffness / self.damping

    @property
    def beta(self) -> float:
        return 1.0

    @property
    def gamma(self) -> float:
        return -(self.stiffness**2) / self.damping

    @property
    def delta(self) -> float:
        return self.stiffness

    def dynamics_matrix(self, velocity: float) -> np.ndarray:
        """``A^(k)`` of (5.3) for a regime of constant virtual velocity, shape ``(3, 3)``."""
        return np.array(
            [[self.alpha, self.beta, 0.0], [0.0, 0.0, velocity], [0.0, 0.0, 0.0]], dtype=float
        )

    def observation_matrix(self) -> np.ndarray:
        """``C^(k)`` of (5.4), shape ``(1, 3)``; the same in every regime."""
        return np.array([[self.gamma, self.delta, 0.0]], dtype=float)


def _check_dt(dt: float) -> None:
    if not (np.isfinite(dt) and dt > 0):
        raise MaxwellParameterError(f"dt must be positive and finite, got {dt!r}")


def virtual_displacement(
    force: np.ndarray,
    dt: float,
    stiffness: float = DEFAULT_STIFFNESS,
    damping: float = DEFAULT_DAMPING,
) -> np.ndarray:
    """Virtual blade displacement from force, the discrete form of (5.5).

    ``x[n] = f[n] / E + (1 / eta) * sum_{k<n} f[k] * dt``.

    Parameters
    ----------
    force : ndarray, shape (..., n_samples)
        Force profiles, samples along the last axis.
    dt : float
        Sampling step in seconds.
    stiffness, damping : float
        Maxwell ``E`` and ``eta``.

    Returns
    -------
    ndarray, shape (..., n_samples)
    """
    system = MaxwellSystem(stiffness, damping)
    _check_dt(dt)
    f = np.asarray(force, dtype=float)
    integral = np.cumsum(f, axis=-1) - f  # exclusive running sum, sum_{k<n} f[k]
    return f / system.stiffness + integral * (dt / system.damping)


def virtual_velocity(
    force: np.ndarray,
    dt: float,
    stiffness: float = DEFAULT_STIFFNESS,
    damping: float = DEFAULT_DAMPING,
) -> np.ndarray:
    """Virtual blade velocity: forward difference of :func:`virtual_displacement`.

    Parameters
    ----------
    force : ndarray, shape (..., n_samples)
    dt, stiffness, damping : float
        As in :func:`virtual_displacement`.

    Returns
    -------
    ndarray, shape (..., n_samples - 1)
        ``(x[n+1] - x[n]) / dt``, the observations of the HMM (Fig. 5.4b).
    """
    x = virtual_displacement(force, dt, stiffness, damping)
    return np.diff(x, axis=-1) / dt


@dataclass(frozen=True)
class SimulatedProfiles:
    """Output of the forward simulation; every array has shape ``(n_profiles, n_samples)``."""

    displacement: np.ndarray
    latent_force: np.ndarray
    force: np.ndarray


def simulate_force(
    velocity: np.ndarray,
    dt: float,
    stiffness: float = DEFAULT_STIFFNESS,
    damping: float = DEFAULT_DAMPING,
    initial_force: np.ndarray | float = 0.0,
) -> SimulatedProfiles:
    """Forward simulation of the SLDS (5.3, 5.4) driven by a virtual velocity, explicit Euler.

    ``x[n+1] = x[n] + dt * v[n]``, ``g[n+1] = g[n] + dt * (alpha * g[n] + beta * x[n])`` and
    ``y[n] = gamma * g[n] + delta * x[n]``, started from ``x[0] = f0 / E`` and ``g[0] = 0`` so
    that ``y[0] = f0`` (disturbance- and noise-free, as in the thesis).

    Parameters
    ----------
    velocity : ndarray, shape (..., n_samples - 1)
        Virtual velocity of each step (one regime draw ``v_k`` per step).
    dt, stiffness, damping : float
        Sampling step and Maxwell coefficients.
    initial_force : float or ndarray, shape (...)
        Force at the first sample (0 for onset-aligned profiles).

    Returns
    -------
    SimulatedProfiles
        Displacement ``x``, latent force ``g`` and observed force ``y``, each of shape
        ``(..., n_samples)``.
    """
    system = MaxwellSystem(stiffness, damping)
    _check_dt(dt)
    v = np.asarray(velocity, dtype=float)
    f0 = np.broadcast_to(np.asarray(initial_force, dtype=float), v.shape[:-1])
    n_steps = v.shape[-1]
    x = np.empty((*v.shape[:-1], n_steps + 1))
    x[..., 0] = f0 / system.stiffness
    x[..., 1:] = x[..., :1] + np.cumsum(v * dt, axis=-1)
    g = np.empty_like(x)
    g[..., 0] = 0.0
    decay = 1.0 + dt * system.alpha
    for n in range(n_steps):
        g[..., n + 1] = decay * g[..., n] + dt * system.beta * x[..., n]
    y = system.gamma * g + system.delta * x
    return SimulatedProfiles(displacement=x, latent_force=g, force=y)
