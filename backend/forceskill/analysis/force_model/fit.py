"""Fitting the force model to one trial: virtual velocity, multi-start EM, the best start."""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from forceskill.analysis.force_model.fit_result import ForceModelFit
from forceskill.analysis.force_model.multistart_em import (
    MIN_OCCUPANCY_RATIO,
    initial_starts,
    multistart_em,
)
from forceskill.analysis.force_model.profiles import (
    PUBLISHED_DT,
    PUBLISHED_WINDOW,
    InvalidSettingsError,
    canonical_order,
    prepare_profiles,
)
from forceskill.analysis.force_model.regimes import regime_names
from forceskill.analysis.maxwell import DEFAULT_DAMPING, DEFAULT_STIFFNESS, virtual_velocity

logger = logging.getLogger(__name__)

_VARIANCE_FLOOR_RATIO = 1e-6  # variance floor relative to the data variance
_SAME_OPTIMUM_RTOL = 1e-6  # starts whose log-likelihood agrees to this share reached the best


def _stationary(transmat: np.ndarray) -> np.ndarray:
    """Stationary distribution ``pi Q = pi``, shape (K,), by least squares."""
    k = transmat.shape[0]
    system = np.vstack([transmat.T - np.eye(k), np.ones((1, k))])
    rhs = np.zeros(k + 1)
    rhs[-1] = 1.0
    pi = np.linalg.lstsq(system, rhs, rcond=None)[0]
    pi = np.clip(pi, 0.0, None)
    return pi / pi.sum()


def _degeneracy_messages(
    variances: np.ndarray, occupancy: np.ndarray, floor: float, n_samples: int
) -> list[str]:
    """What is wrong with a fit's regimes: a variance on the floor, an empty regime."""
    names = regime_names(len(variances))
    messages = []
    for j, name in enumerate(names):
        if variances[j] <= floor * (1.0 + 1e-9):
            messages.append(
                f"regime {name}: variance collapsed to the floor {floor:.3g} "
                "(the regime fits a few identical samples)"
            )
        if occupancy[j] < max(1.0, MIN_OCCUPANCY_RATIO * n_samples):
            messages.append(
                f"regime {name} is empty: it explains {occupancy[j]:.2f} of {n_samples} samples"
            )
    return messages


def fit_force_model(
    profiles: Any,
    *,
    n_states: int = 2,
    window: int | None = PUBLISHED_WINDOW,
    dt: float = PUBLISHED_DT,
    stiffness: float = DEFAULT_STIFFNESS,
    damping: float = DEFAULT_DAMPING,
    n_starts: int = 8,
    n_iter: int = 1000,
    tol: float = 1e-4,
    screen_iter: int = 5,
    screen_margin: float = 0.03,
    random_state: int | None = 0,
) -> ForceModelFit:
    """Fit the excision force model to one trial's incisions (thesis 5.3, Fig. 5.4d steps 1-3).

    Parameters
    ----------
    profiles : array-like, shape (n_incisions, n_samples)
        Onset-aligned incision force profiles of one trial.
    n_states : int
        Number of regimes K (2 in the thesis).
    window : int or None
        Leading samples of each profile used (120 in the thesis; None = all).
    dt : float
        Sampling step (s).
    stiffness, damping : float
        Maxwell ``E`` (N/cm) and ``eta`` (N s/cm).
    n_starts : int
        EM starts: one k-means, one quantile, the rest random from ``random_state``.
    n_iter : int
        Maximum M-steps per start.
    tol : float
        Convergence threshold on the gain of the total log-likelihood per iteration.
    screen_iter : int
        M-steps after which trailing starts are stopped.
    screen_margin : float
        Nats per sample a start may trail the best plausible start at ``screen_iter`` and
        still continue (on the reference cohort the eventual best trailed by at most 0.021 after
        5 M-steps).
    random_state : int or None
        Seed of the random starts; an int makes the fit reproducible bit for bit.

    Returns
    -------
    ForceModelFit
    """
    settings = {
        "n_states": n_states,
        "window": window,
        "dt": dt,
        "stiffness": stiffness,
        "damping": damping,
        "n_starts": n_starts,
        "n_iter": n_iter,
        "tol": tol,
        "screen_iter": screen_iter,
        "screen_margin": screen_margin,
        "random_state": random_state,
    }
    _validate_settings(settings)
    force = prepare_profiles(profiles, window)
    velocity = virtual_velocity(force, dt, stiffness, damping)
    sequences = np.ascontiguousarray(velocity[canonical_order(velocity)])
    n_seq, n_t = sequences.shape
    n_samples = n_seq * n_t
    data_var = float(sequences.var())
    floor = _VARIANCE_FLOOR_RATIO * data_var
    starts = initial_starts(sequences, n_states, n_starts, random_state, floor)
    outcome = multistart_em(sequences, starts, n_iter, tol, floor, screen_iter, screen_margin)

    leaders = outcome.merged_into
    start_flags = [
        _degeneracy_messages(
            outcome.starts.variances[leaders[s]], outcome.occupancy[s], floor, n_samples
        )
        for s in range(n_starts)
    ]
    healthy = np.array([not flags for flags in start_flags])
    candidates = np.flatnonzero(healthy) if healthy.any() else np.arange(n_starts)
    best = int(candidates[np.argmax(outcome.loglik[candidates])])
    best_ll = float(outcome.loglik[best])
    same = np.abs(outcome.loglik - best_ll) <= _SAME_OPTIMUM_RTOL * max(abs(best_ll), 1.0)
    reached = same & ~outcome.screened
    n_best = int(np.count_nonzero(reached & healthy)) if healthy.any() else int(reached.sum())

    best = int(leaders[best])
    order = np.argsort(outcome.starts.means[best], kind="stable")
    means = outcome.starts.means[best][order]
    variances = outcome.starts.variances[best][order]
    transmat = outcome.starts.transmat[best][np.ix_(order, order)]
    startprob = outcome.starts.startprob[best][order]
    occupancy = outcome.occupancy[best][order]
    stationary = _stationary(transmat)
    leave = np.maximum(1.0 - np.diag(transmat), np.finfo(float).eps)
    dwell = dt / leave

    messages = _degeneracy_messages(variances, occupancy, floor, n_samples)
    if not healthy.any():
        messages.insert(0, "every start ended degenerate; the least bad one is reported")
    elif np.any(outcome.loglik[~healthy] > best_ll):
        messages.append(
            "starts with a higher likelihood collapsed onto repeated identical samples "
            "(e.g. exact zeros) and were set aside"
        )
    spread = np.concatenate([means, np.log(variances)])
    if n_states > 1 and np.ptp(means) <= 1e-6 * max(np.abs(spread).max(), 1.0):
        messages.append("the regimes coincide: the data show no switching to model")
    degenerate = bool(messages)
    names = regime_names(n_states)
    for j, name in enumerate(names):
        if dwell[j] > n_t * dt:
            messages.append(
                f"regime {name}: mean dwell time {dwell[j]:.3g} s exceeds the analysis window "
                f"({n_t * dt:.3g} s); the chain rarely leaves it"
            )
    converged = bool(outcome.converged[best])
    if not converged:
        messages.append(f"EM did not converge within n_iter={n_iter} (tol={tol}); raise n_iter")
    for message in messages:
        level = logging.WARNING if degenerate or not converged else logging.INFO
        logger.log(level, "force model fit: %s", message)

    n_params = n_states * 2 + n_states * (n_states - 1) + (n_states - 1)
    return ForceModelFit(
        means=tuple(float(v) for v in means),
        variances=tuple(float(v) for v in variances),
        transmat=tuple(tuple(float(v) for v in row) for row in transmat),
        startprob=tuple(float(v) for v in startprob),
        stationary=tuple(float(v) for v in stationary),
        dwell_time_s=tuple(float(v) for v in dwell),
        occupancy=tuple(float(v) for v in occupancy),
        loglik=best_ll,
        loglik_per_sample=best_ll / n_samples,
        bic=float(-2.0 * best_ll + n_params * math.log(n_samples)),
        n_samples=n_samples,
        n_sequences=n_seq,
        n_starts=n_starts,
        n_best=n_best,
        n_screened=int(outcome.screened.sum()),
        start_logliks=tuple(float(v) for v in outcome.loglik),
        converged=converged,
        n_iter_run=int(outcome.n_iter[best]),
        degenerate=degenerate,
        messages=tuple(messages),
        settings=settings,
    )


def _validate_settings(settings: dict[str, Any]) -> None:
    """Refuse (InvalidSettingsError) a hyperparameter out of range, naming it."""

    def positive_int(name: str, minimum: int) -> None:
        value = settings[name]
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
            raise InvalidSettingsError(f"{name} must be an integer >= {minimum}, got {value!r}")

    positive_int("n_states", 1)
    positive_int("n_starts", 2)
    positive_int("n_iter", 1)
    positive_int("screen_iter", 0)
    if settings["window"] is not None:
        positive_int("window", 3)
    if not (isinstance(settings["screen_margin"], int | float) and settings["screen_margin"] >= 0):
        raise InvalidSettingsError(
            f"screen_margin must be a number >= 0, got {settings['screen_margin']!r}"
        )
    for name in ("dt", "stiffness", "damping", "tol"):
        value = settings[name]
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise InvalidSettingsError(f"{name} must be a positive finite number, got {value!r}")
