"""Deterministic multi-start EM for the 1-D Gaussian HMM, all starts iterated together.

Starts (k-means, quantile, narrow/wide pairs, seeded random) share one emission evaluation and
one vectorised M-step per iteration through hmmlearn's compiled forward-backward kernels;
starts that meet are followed once, starts trailing far behind are stopped early.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from hmmlearn import _hmmc
from sklearn.utils import check_random_state

_LOG_2PI = math.log(2.0 * math.pi)
MIN_OCCUPANCY_RATIO = 0.005  # a regime holding less than this share of samples is "empty"
_MERGE_TOL = 1e-3  # running starts this close in (means, log variances, Q) follow one EM path


@dataclass
class _Starts:
    """Parameters of all EM starts, leading axis = start; shapes (S, K), (S, K, K)."""

    startprob: np.ndarray
    transmat: np.ndarray
    means: np.ndarray
    variances: np.ndarray


def _kmeans_1d(x: np.ndarray, n_states: int, n_iter: int = 100) -> np.ndarray:
    """Deterministic 1-D Lloyd k-means from quantile centres; returns labels, shape (n,)."""
    centres = np.quantile(x, (np.arange(n_states) + 0.5) / n_states)
    labels = np.zeros(x.shape, dtype=int)
    for _ in range(n_iter):
        labels = np.argmin(np.abs(x[:, None] - centres[None, :]), axis=1)
        updated = np.array(
            [x[labels == k].mean() if np.any(labels == k) else centres[k] for k in range(n_states)]
        )
        if np.array_equal(updated, centres):
            break
        centres = updated
    return labels


def initial_starts(
    sequences: np.ndarray, n_states: int, n_starts: int, random_state: Any, floor: float
) -> _Starts:
    """Starts in a fixed order: k-means, quantile, two narrow/wide pairs, then seeded random.

    The narrow/wide starts reach optima where one regime is a tight force level and the other
    a loose one, which equal-spread starts (hmmlearn's) rarely find.
    """
    x = sequences.ravel()
    k = n_states
    data_var = float(x.var())
    startprob = np.full((n_starts, k), 1.0 / k)
    transmat = np.empty((n_starts, k, k))
    means = np.empty((n_starts, k))
    variances = np.empty((n_starts, k))
    sticky = np.full((k, k), 0.1 / max(k - 1, 1))
    np.fill_diagonal(sticky, 0.9)

    labels = _kmeans_1d(x, k).reshape(sequences.shape)
    flat = labels.ravel()
    counts = np.ones((k, k))
    np.add.at(counts, (labels[:, :-1].ravel(), labels[:, 1:].ravel()), 1.0)
    transmat[0] = counts / counts.sum(axis=1, keepdims=True)
    first = np.bincount(labels[:, 0], minlength=k) + 1.0
    startprob[0] = first / first.sum()
    for j in range(k):
        members = x[flat == j]
        means[0, j] = members.mean() if members.size else x.mean()
        variances[0, j] = max(members.var() if members.size > 1 else data_var, floor)

    rng = check_random_state(random_state)
    levels = (np.arange(k) + 1.0) / (k + 1.0)
    for s in range(1, n_starts):
        transmat[s] = sticky
        if s == 1:  # quantile means, equal spread
            means[s] = np.quantile(x, levels)
            variances[s] = data_var / k
        elif s in (2, 3):  # close means, one narrow and one wide regime (either way round)
            means[s] = np.quantile(x, 0.4 + 0.2 * levels)
            variances[s] = data_var * np.geomspace(0.05, 1.0, k)[:: 1 if s == 2 else -1]
        else:  # seeded random: data points as means, spreads over 1.5 decades
            means[s] = np.sort(rng.choice(x, size=k, replace=False))
            variances[s] = data_var * 10.0 ** rng.uniform(-1.5, 0.0, size=k)
            transmat[s] = rng.dirichlet(np.ones(k) + 4.0 * np.eye(k)[0], size=k)
            for j in range(k):  # put the heavy Dirichlet weight on the diagonal
                transmat[s, j] = np.roll(transmat[s, j], j)
        variances[s] = np.maximum(variances[s], floor)
    return _Starts(startprob, transmat, means, variances)


def _emission_scaled(
    x: np.ndarray, means: np.ndarray, variances: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame Gaussian likelihoods rescaled by their maximum over regimes.

    Parameters
    ----------
    x : ndarray, shape (N * T,)
        All sequences concatenated.
    means, variances : ndarray, shape (S, K)

    Returns
    -------
    frameprob : ndarray, shape (S, N * T, K)
        Likelihoods divided by their per-frame maximum (so the largest is 1).
    offset : ndarray, shape (S,)
        Sum of the log of the removed maxima: ``loglik = scaled loglik + offset``.
    """
    inv_sd = 1.0 / np.sqrt(variances)
    z = (x[None, :, None] - means[:, None, :]) * inv_sd[:, None, :]
    logb = (np.log(inv_sd) - 0.5 * _LOG_2PI)[:, None, :] - 0.5 * (z * z)
    peak = logb[..., 0].copy()
    for j in range(1, logb.shape[-1]):  # an elementwise max is much faster than a K-axis reduce
        np.maximum(peak, logb[..., j], out=peak)
    return np.exp(logb - peak[..., None]), peak.sum(axis=1)


@dataclass(frozen=True)
class _Expectation:
    """E-step sufficient statistics of every active start."""

    loglik: np.ndarray  # (S_active,)
    occupancy: np.ndarray  # (S_active, K), sum of posteriors
    first: np.ndarray  # (S_active, K), posteriors of the first frames summed over sequences
    weighted_sum: np.ndarray  # (S_active, K), sum of posterior * x
    weighted_square: np.ndarray  # (S_active, K), sum of posterior * x**2
    xi_sum: np.ndarray  # (S_active, K, K), expected transition counts

    def take(self, rows: np.ndarray) -> _Expectation:
        """The statistics of a subset of the starts."""
        return _Expectation(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})


def _expectation(x: np.ndarray, n_t: int, starts: _Starts, active: np.ndarray) -> _Expectation:
    """E-step of the active starts with hmmlearn's scaled forward-backward kernels.

    ``x`` holds the sequences concatenated, shape (N * T,), each of length ``n_t``.
    """
    frameprob, offset = _emission_scaled(x, starts.means[active], starts.variances[active])
    n_total, k = frameprob.shape[1:]
    loglik = offset.copy()
    forward = np.empty_like(frameprob)
    backward = np.empty_like(frameprob)
    for a, s in enumerate(active):
        startprob, transmat = starts.startprob[s], starts.transmat[s]
        for begin in range(0, n_total, n_t):
            fp = frameprob[a, begin : begin + n_t]
            logprob, fwd, scaling = _hmmc.forward_scaling(startprob, transmat, fp)
            backward[a, begin : begin + n_t] = _hmmc.backward_scaling(
                startprob, transmat, fp, scaling
            )
            forward[a, begin : begin + n_t] = fwd
            loglik[a] += logprob
    # Expected transitions, xi_t(i, j) = fwd_t(i) Q(i, j) b_{t+1}(j) bwd_{t+1}(j) with the
    # scaled lattices (hmmlearn's compute_scaling_xi_sum), summed within sequences at once.
    n_seq = n_total // n_t
    ahead = (frameprob * backward).reshape(-1, n_seq, n_t, k)[:, :, 1:]
    behind = forward.reshape(-1, n_seq, n_t, k)[:, :, :-1]
    xi_sum = np.empty((len(active), k, k))
    for i in range(k):
        for j in range(k):
            xi_sum[:, i, j] = _sum_frames(behind[..., i] * ahead[..., j])
    xi_sum *= starts.transmat[active]
    posteriors = forward * backward
    total = posteriors[..., 0].copy()
    for j in range(1, k):
        total += posteriors[..., j]
    posteriors /= total[..., None]
    columns = [posteriors[..., j] for j in range(k)]
    return _Expectation(
        loglik=loglik,
        occupancy=np.stack([_sum_frames(c) for c in columns], axis=1),
        first=posteriors[:, ::n_t, :].sum(axis=1),
        weighted_sum=np.stack([_sum_frames(c * x) for c in columns], axis=1),
        weighted_square=np.stack([_sum_frames(c * (x * x)) for c in columns], axis=1),
        xi_sum=xi_sum,
    )


def _sum_frames(values: np.ndarray) -> np.ndarray:
    """Sum over every axis but the first (starts); per-regime slices keep this fast."""
    return values.reshape(values.shape[0], -1).sum(axis=1)


def _maximisation(stats: _Expectation, floor: float) -> _Starts:
    """Maximum-likelihood M-step (no priors) for the active starts at once, shapes (S, ...)."""
    safe = np.maximum(stats.occupancy, np.finfo(float).tiny)
    means = stats.weighted_sum / safe
    variances = np.maximum(stats.weighted_square / safe - means * means, floor)
    startprob = stats.first / stats.first.sum(axis=1, keepdims=True)
    rows = stats.xi_sum.sum(axis=2, keepdims=True)
    k = stats.xi_sum.shape[-1]
    transmat = np.where(rows > 0, stats.xi_sum / np.where(rows > 0, rows, 1.0), 1.0 / k)
    return _Starts(startprob, transmat, means, variances)


def _signatures(starts: _Starts, active: np.ndarray) -> np.ndarray:
    """Label-free parameter vectors of the active starts, shape (A, 2K + K^2).

    Regimes are sorted by mean, so two starts on one optimum with swapped labels agree.
    """
    order = np.argsort(starts.means[active], axis=1, kind="stable")
    means = np.take_along_axis(starts.means[active], order, axis=1)
    log_variances = np.log(np.take_along_axis(starts.variances[active], order, axis=1))
    transmat = np.take_along_axis(starts.transmat[active], order[:, :, None], axis=1)
    transmat = np.take_along_axis(transmat, order[:, None, :], axis=2)
    return np.concatenate([means, log_variances, transmat.reshape(active.size, -1)], axis=1)


@dataclass(frozen=True)
class EMOutcome:
    """Where every start ended: parameters, log-likelihood, occupancy and how it stopped."""

    starts: _Starts
    loglik: np.ndarray  # (S,)
    occupancy: np.ndarray  # (S, K)
    converged: np.ndarray  # (S,) bool
    screened: np.ndarray  # (S,) bool, stopped early because it trailed the leader
    n_iter: np.ndarray  # (S,) int
    merged_into: np.ndarray  # (S,) int, the start each one was followed as (itself if none)


def _plausible(variances: np.ndarray, occupancy: np.ndarray, floor: float) -> np.ndarray:
    """Starts, shape (S,), whose regimes all keep some spread and some samples."""
    n_samples = occupancy.sum(axis=1, keepdims=True)
    return np.all(variances > 10.0 * floor, axis=1) & np.all(
        occupancy >= np.maximum(1.0, MIN_OCCUPANCY_RATIO * n_samples), axis=1
    )


def multistart_em(
    sequences: np.ndarray,
    starts: _Starts,
    n_iter: int,
    tol: float,
    floor: float,
    screen_iter: int,
    screen_margin: float,
) -> EMOutcome:
    """Run EM from every start until its log-likelihood gain drops below ``tol``.

    A start is converged only when the gain fell below ``tol`` within ``n_iter`` M-steps (the
    check hmmlearn's monitor does not make honestly). Reported parameters are those at which
    the reported log-likelihood was evaluated.

    Two cost savers, both reported: running starts whose parameters agree to ``_MERGE_TOL``
    are on one EM path, so the later is followed as the earlier (``merged_into``); and after
    ``screen_iter`` M-steps, starts trailing the best plausible start by more than
    ``screen_margin`` nats per sample are stopped (``screened``) and never count as having
    reached the best optimum.
    """
    n_starts, k = starts.means.shape
    n_t = sequences.shape[1]
    x = sequences.ravel()
    loglik = np.full(n_starts, -np.inf)
    occupancy = np.zeros((n_starts, k))
    converged = np.zeros(n_starts, dtype=bool)
    screened = np.zeros(n_starts, dtype=bool)
    iterations = np.zeros(n_starts, dtype=int)
    merged_into = np.arange(n_starts)
    active = np.arange(n_starts)
    for step in range(n_iter + 1):
        stats = _expectation(x, n_t, starts, active)
        occupancy[active] = stats.occupancy
        gain = stats.loglik - loglik[active]
        loglik[active] = stats.loglik
        done = gain < tol  # the first pass has an infinite gain
        converged[active[done]] = True
        if step == screen_iter:
            leaders = np.flatnonzero(_plausible(starts.variances, occupancy, floor))
            if leaders.size:
                threshold = loglik[leaders].max() - screen_margin * x.size
                trailing = ~done & (stats.loglik < threshold)
                screened[active[trailing]] = True
                done |= trailing
        if step == n_iter:
            break
        keep = np.flatnonzero(~done)
        active = active[keep]
        if active.size == 0:
            break
        updated = _maximisation(stats.take(keep), floor)
        starts.startprob[active] = updated.startprob
        starts.transmat[active] = updated.transmat
        starts.means[active] = updated.means
        starts.variances[active] = updated.variances
        iterations[active] += 1
        active = _merge_duplicates(starts, active, merged_into)
    for s in range(n_starts):  # followers take the outcome of the start they joined
        leader = merged_into[s]
        if leader != s:
            loglik[s], converged[s] = loglik[leader], converged[leader]
            screened[s], occupancy[s] = screened[leader], occupancy[leader]
            iterations[s] = iterations[leader]
    return EMOutcome(starts, loglik, occupancy, converged, screened, iterations, merged_into)


def _merge_duplicates(starts: _Starts, active: np.ndarray, merged_into: np.ndarray) -> np.ndarray:
    """Drop running starts that coincide with an earlier running start; returns the rest."""
    signatures = _signatures(starts, active)
    distance = np.abs(signatures[:, None, :] - signatures[None, :, :]).max(axis=2)
    keep: list[int] = []
    for i, s in enumerate(active):
        twin = next((j for j in keep if distance[j, i] < _MERGE_TOL), None)
        if twin is None:
            keep.append(i)
        else:
            leader = int(active[twin])
            merged_into[merged_into == s] = leader
    return active[keep]
