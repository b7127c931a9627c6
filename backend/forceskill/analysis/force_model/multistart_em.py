"""Deterministic multi-start EM for the 1-D Gaussian HMM, all starts iterated together.

Starts (k-means, quantile, narrow/wide pairs, seeded random) share one emission evaluation and
one vectorised M-step per iteration through hmmlearn's compiled forward-backward kernels;
starts that meet are followed once, starts trailing far behind are stopped early.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from hmmlearn import _hmmc
from sklearn.utils import check_random_state

_LOG_2PI = math.log(2.0 * math.pi)
MIN_OCCUPANCY_RATIO = 0.005  # a regime holding less than this share of samples is "empty"
_MERGE_TOL = 3e-2
"""Running starts this close (max abs difference of means, log variances and Q, regimes sorted
by mean) follow one EM path. 3e-2 rather than 1e-3 spends a fifth fewer E-steps on the 18
reference trials with the same best log-likelihood (to 2e-4 nats) and the same n_best on
every trial (benchmarks/force_model.py prints both)."""
_MAX_EXTRAPOLATION = 3.0  # the longest SQUAREM step, in EM steps' lengths (|a|)


@dataclass
class _Starts:
    """Parameters of all EM starts, leading axis = start; shapes (S, K), (S, K, K)."""

    startprob: np.ndarray
    transmat: np.ndarray
    means: np.ndarray
    variances: np.ndarray

    def take(self, rows: np.ndarray) -> _Starts:
        """A copy of some starts' parameters."""
        return _Starts(
            self.startprob[rows], self.transmat[rows], self.means[rows], self.variances[rows]
        )


def _nearest(x: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index of each point's nearest centre, the first on a tie: ``argmin`` over the distances
    to every centre, found one centre at a time (a quarter of argmin's time for K = 2)."""
    labels = np.zeros(x.shape, dtype=np.intp)
    best = np.abs(x - centres[0])
    for j in range(1, len(centres)):
        distance = np.abs(x - centres[j])
        closer = distance < best
        labels[closer] = j
        if j + 1 < len(centres):
            np.minimum(best, distance, out=best)
    return labels


def _kmeans_1d(x: np.ndarray, centres: np.ndarray, n_iter: int = 100) -> np.ndarray:
    """Deterministic 1-D Lloyd k-means from the given centres; returns labels, shape (n,)."""
    n_states = len(centres)
    labels = np.zeros(x.shape, dtype=int)
    for _ in range(n_iter):
        labels = _nearest(x, centres)
        counts = np.bincount(labels, minlength=n_states)
        sums = np.bincount(labels, weights=x, minlength=n_states)
        updated = np.where(counts > 0, sums / np.maximum(counts, 1), centres)
        if np.array_equal(updated, centres):
            break
        centres = updated
    return labels


@functools.cache
def _spreads(k: int) -> np.ndarray:
    """Relative spreads of the narrow/wide starts' regimes, 0.05 to 1 (read-only, shared)."""
    spreads = np.geomspace(0.05, 1.0, k)
    spreads.flags.writeable = False
    return spreads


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

    levels = (np.arange(k) + 1.0) / (k + 1.0)
    # every quantile the starts use, from one partial sort of the data
    quantiles = np.quantile(
        x, np.concatenate([(np.arange(k) + 0.5) / k, levels, 0.4 + 0.2 * levels])
    )
    kmeans_centres, quantile_means, close_means = quantiles.reshape(3, k)
    labels = _kmeans_1d(x, kmeans_centres).reshape(sequences.shape)
    flat = labels.ravel()
    pairs = (labels[:, :-1] * k + labels[:, 1:]).ravel()
    counts = 1.0 + np.bincount(pairs, minlength=k * k).reshape(k, k)
    transmat[0] = counts / counts.sum(axis=1, keepdims=True)
    first = np.bincount(labels[:, 0], minlength=k) + 1.0
    startprob[0] = first / first.sum()
    for j in range(k):
        members = x[flat == j]
        means[0, j] = members.mean() if members.size else x.mean()
        variances[0, j] = max(members.var() if members.size > 1 else data_var, floor)

    rng = check_random_state(random_state)
    spreads = _spreads(k)
    for s in range(1, n_starts):
        transmat[s] = sticky
        if s == 1:  # quantile means, equal spread
            means[s] = quantile_means
            variances[s] = data_var / k
        elif s in (2, 3):  # close means, one narrow and one wide regime (either way round)
            means[s] = close_means
            variances[s] = data_var * spreads[:: 1 if s == 2 else -1]
        else:  # seeded random: data points as means, spreads over 1.5 decades
            means[s] = np.sort(rng.choice(x, size=k, replace=False))
            variances[s] = data_var * 10.0 ** rng.uniform(-1.5, 0.0, size=k)
            transmat[s] = rng.dirichlet(np.ones(k) + 4.0 * np.eye(k)[0], size=k)
            for j in range(1, k):  # put the heavy Dirichlet weight on the diagonal (np.roll)
                transmat[s, j] = transmat[s, j, (np.arange(k) - j) % k]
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
    # computed regime-major, (S, K, N * T): numpy broadcasts and reduces along a long last axis
    # several times faster than along a last axis of K = 2; hmmlearn's kernels get frame-major
    inv_sd = 1.0 / np.sqrt(variances)
    z = (x[None, None, :] - means[:, :, None]) * inv_sd[:, :, None]
    logb = (np.log(inv_sd) - 0.5 * _LOG_2PI)[:, :, None] - 0.5 * (z * z)
    peak = logb[:, 0].copy()
    for j in range(1, logb.shape[1]):
        np.maximum(peak, logb[:, j], out=peak)
    frameprob = np.empty((means.shape[0], x.size, means.shape[1]))
    for j in range(logb.shape[1]):
        np.exp(logb[:, j] - peak, out=frameprob[..., j])
    return frameprob, peak.sum(axis=1)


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
        return _Expectation(
            self.loglik[rows],
            self.occupancy[rows],
            self.first[rows],
            self.weighted_sum[rows],
            self.weighted_square[rows],
            self.xi_sum[rows],
        )


def _expectation(x: np.ndarray, n_t: int, starts: _Starts, active: np.ndarray) -> _Expectation:
    """E-step of the active starts with hmmlearn's scaled forward-backward kernels.

    ``x`` holds the sequences concatenated, shape (N * T,), each of length ``n_t``.
    """
    frameprob, offset = _emission_scaled(x, starts.means[active], starts.variances[active])
    n_total, k = frameprob.shape[1:]
    loglik = offset.copy()
    forwards: list[np.ndarray] = []
    backwards: list[np.ndarray] = []
    keep_forward, keep_backward = forwards.append, backwards.append  # bound once: ~50k calls
    forward_scaling, backward_scaling = _hmmc.forward_scaling, _hmmc.backward_scaling
    for a, sequences in enumerate(frameprob.reshape(len(active), n_total // n_t, n_t, k)):
        startprob, transmat = starts.startprob[active[a]], starts.transmat[active[a]]
        scaled_loglik = 0.0
        for fp in sequences:
            logprob, fwd, scaling = forward_scaling(startprob, transmat, fp)
            keep_forward(fwd)
            keep_backward(backward_scaling(startprob, transmat, fp, scaling))
            scaled_loglik += logprob
        loglik[a] += scaled_loglik
    forward = np.concatenate(forwards).reshape(frameprob.shape)
    backward = np.concatenate(backwards).reshape(frameprob.shape)
    # Expected transitions, xi_t(i, j) = fwd_t(i) Q(i, j) b_{t+1}(j) bwd_{t+1}(j) with the
    # scaled lattices (hmmlearn's compute_scaling_xi_sum), summed over all frame pairs by one
    # matrix product; each sequence's first frame is zeroed ahead so no pair spans two.
    ahead = frameprob * backward
    ahead[:, ::n_t] = 0.0
    xi_sum = np.matmul(forward[:, :-1].transpose(0, 2, 1), ahead[:, 1:])
    xi_sum *= starts.transmat[active]
    # Posteriors fwd * bwd / their per-frame total, regime-major (S, K, N * T), so that one
    # matrix product with the columns [1, x, x**2] gives occupancy, sum of posterior * x and of
    # posterior * x**2 for every start and regime at once.
    unnormalised = forward * backward
    total = unnormalised[..., 0].copy()
    for j in range(1, k):
        total += unnormalised[..., j]
    posteriors = np.empty((len(active), k, n_total))
    for j in range(k):
        np.divide(unnormalised[..., j], total, out=posteriors[:, j])
    powers = np.empty((n_total, 3))
    powers[:, 0], powers[:, 1], powers[:, 2] = 1.0, x, x * x
    moments = (posteriors.reshape(-1, n_total) @ powers).reshape(len(active), k, 3)
    return _Expectation(
        loglik=loglik,
        occupancy=moments[..., 0],
        first=posteriors[:, :, ::n_t].sum(axis=2),
        weighted_sum=moments[..., 1],
        weighted_square=moments[..., 2],
        xi_sum=xi_sum,
    )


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
    rows = active[:, None]
    means = starts.means[rows, order]
    log_variances = np.log(starts.variances[rows, order])
    transmat = starts.transmat[rows[:, :, None], order[:, :, None], order[:, None, :]]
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

    Plain EM runs for the first ``screen_iter`` M-steps; then the starts still running are
    accelerated by SQUAREM (Varadhan and Roland 2008): two EM steps, a squared extrapolation
    along them, kept only where it does not lower the likelihood, then one more EM step.

    Two cost savers, both reported: running starts whose parameters agree to ``_MERGE_TOL``
    are on one EM path, so the later is followed as the earlier (``merged_into``); and after
    ``screen_iter`` M-steps, starts trailing the best plausible start by more than
    ``screen_margin`` nats per sample are stopped (``screened``) and never count as having
    reached the best optimum.
    """
    run = _Run.begin(sequences, starts)
    active = run.plain_em(n_iter, tol, floor, screen_iter, screen_margin)
    active = run.squarem(active, n_iter, tol, floor)
    return run.outcome()


@dataclass
class _Run:
    """The state of every start through the EM run (leading axis = start)."""

    x: np.ndarray  # (N * T,) the sequences concatenated
    n_t: int
    starts: _Starts
    loglik: np.ndarray  # (S,) at the last accepted evaluation
    occupancy: np.ndarray  # (S, K)
    converged: np.ndarray  # (S,) bool
    screened: np.ndarray  # (S,) bool
    iterations: np.ndarray  # (S,) M-steps applied
    merged_into: np.ndarray  # (S,)

    @classmethod
    def begin(cls, sequences: np.ndarray, starts: _Starts) -> _Run:
        n_starts, k = starts.means.shape
        return cls(
            x=sequences.ravel(),
            n_t=sequences.shape[1],
            starts=starts,
            loglik=np.full(n_starts, -np.inf),
            occupancy=np.zeros((n_starts, k)),
            converged=np.zeros(n_starts, dtype=bool),
            screened=np.zeros(n_starts, dtype=bool),
            iterations=np.zeros(n_starts, dtype=int),
            merged_into=np.arange(n_starts),
        )

    def evaluate(self, active: np.ndarray, tol: float) -> tuple[_Expectation, np.ndarray]:
        """E-step at the starts' current parameters; records it; returns it and who converged."""
        stats = _expectation(self.x, self.n_t, self.starts, active)
        gain = stats.loglik - self.loglik[active]
        self.loglik[active] = stats.loglik
        self.occupancy[active] = stats.occupancy
        done = gain < tol  # a first evaluation has an infinite gain
        self.converged[active[done]] = True
        return stats, done

    def step(self, active: np.ndarray, stats: _Expectation, floor: float) -> None:
        """One M-step of the active starts from their E-step statistics."""
        self.write(active, _maximisation(stats, floor))
        self.iterations[active] += 1

    def write(self, active: np.ndarray, updated: _Starts) -> None:
        """Set the active starts' parameters."""
        for name in ("startprob", "transmat", "means", "variances"):
            getattr(self.starts, name)[active] = getattr(updated, name)

    def plain_em(
        self, n_iter: int, tol: float, floor: float, screen_iter: int, margin: float
    ) -> np.ndarray:
        """Plain EM up to M-step ``screen_iter`` (screening there); returns the starts running."""
        active = np.arange(self.starts.means.shape[0])
        for step in range(min(screen_iter, n_iter) + 1):
            stats, done = self.evaluate(active, tol)
            if step == screen_iter:
                leaders = np.flatnonzero(_plausible(self.starts.variances, self.occupancy, floor))
                if leaders.size:
                    threshold = self.loglik[leaders].max() - margin * self.x.size
                    trailing = ~done & (stats.loglik < threshold)
                    self.screened[active[trailing]] = True
                    done |= trailing
            rows = self.still_running(active, done, n_iter)
            active = active[rows]
            if active.size == 0:
                break
            self.step(active, stats.take(rows), floor)
            active = _merge_duplicates(self.starts, active, self.merged_into)
        return active

    def squarem(self, active: np.ndarray, n_iter: int, tol: float, floor: float) -> np.ndarray:
        """SQUAREM cycles until every start converged or used its ``n_iter`` M-steps.

        A cycle: evaluate the origin, one EM step, evaluate, a second EM step, then the
        extrapolation (``accelerate``). Each start stops at the first evaluation whose gain is
        below ``tol``, with the parameters evaluated there.
        """
        while active.size:
            stats, done = self.evaluate(active, tol)
            rows = self.still_running(active, done, n_iter)
            active, stats = active[rows], stats.take(rows)
            if active.size == 0:
                break
            origin = self.starts.take(active)
            self.step(active, stats, floor)
            stats, done = self.evaluate(active, tol)
            rows = self.still_running(active, done, n_iter)
            active, stats, origin = active[rows], stats.take(rows), origin.take(rows)
            if active.size == 0:
                break
            first = self.starts.take(active)
            self.step(active, stats, floor)
            active = self.accelerate(active, origin, first, stats.loglik, n_iter, tol, floor)
            active = _merge_duplicates(self.starts, active, self.merged_into)
        return active

    def still_running(self, active: np.ndarray, done: np.ndarray, n_iter: int) -> np.ndarray:
        """Rows of the starts neither converged nor out of M-steps."""
        return np.flatnonzero(~done & (self.iterations[active] < n_iter))

    def accelerate(
        self,
        active: np.ndarray,
        origin: _Starts,
        first: _Starts,
        first_loglik: np.ndarray,
        n_iter: int,
        tol: float,
        floor: float,
    ) -> np.ndarray:
        """Try the squared extrapolation from ``origin`` through two EM steps.

        Where it does not fall below the first EM step's likelihood it is kept (and stops
        there when its gain is below ``tol``, or when no M-step is left), else one more EM step
        is taken from it; elsewhere the second EM step stands. Returns the starts whose
        current parameters await evaluation.
        """
        trial = _squared_extrapolation(origin, first, self.starts.take(active), floor)
        stats = _tentative_expectation(self.x, self.n_t, trial)
        rows = np.flatnonzero(np.isfinite(stats.loglik) & (stats.loglik >= first_loglik))
        kept = active[rows]
        self.write(kept, trial.take(rows))
        self.loglik[kept] = stats.loglik[rows]
        self.occupancy[kept] = stats.occupancy[rows]
        done = stats.loglik[rows] - first_loglik[rows] < tol
        self.converged[kept[done]] = True
        going = np.flatnonzero(~done & (self.iterations[kept] < n_iter))
        self.step(kept[going], stats.take(rows[going]), floor)
        awaiting = np.ones(active.size, dtype=bool)
        awaiting[rows] = False
        awaiting[rows[going]] = True
        return active[awaiting]

    def outcome(self) -> EMOutcome:
        """Where every start ended; followers take the outcome of the start they joined."""
        for s, leader in enumerate(self.merged_into):
            if leader != s:
                self.loglik[s], self.converged[s] = self.loglik[leader], self.converged[leader]
                self.screened[s], self.occupancy[s] = self.screened[leader], self.occupancy[leader]
                self.iterations[s] = self.iterations[leader]
        return EMOutcome(
            self.starts,
            self.loglik,
            self.occupancy,
            self.converged,
            self.screened,
            self.iterations,
            self.merged_into,
        )


def _tentative_expectation(x: np.ndarray, n_t: int, trial: _Starts) -> _Expectation:
    """E-step at extrapolated points, any of which may be too far off to evaluate: those
    get a log-likelihood of -inf (so they are refused) instead of failing the fit."""
    rows = np.arange(len(trial.means))
    with np.errstate(all="ignore"):
        try:
            return _expectation(x, n_t, trial, rows)
        except ValueError:  # a forward pass underflowed; find which point it was
            pass
        parts = []
        for s in rows:
            try:
                parts.append(_expectation(x, n_t, trial, rows[s : s + 1]))
            except ValueError:
                parts.append(_unusable(len(trial.means[s])))
    return _Expectation(
        **{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(parts[0])}
    )


def _unusable(k: int) -> _Expectation:
    """The statistics of a point that could not be evaluated (refused by its -inf)."""
    return _Expectation(
        loglik=np.array([-np.inf]),
        occupancy=np.zeros((1, k)),
        first=np.zeros((1, k)),
        weighted_sum=np.zeros((1, k)),
        weighted_square=np.zeros((1, k)),
        xi_sum=np.zeros((1, k, k)),
    )


def _squared_extrapolation(
    origin: _Starts, first: _Starts, second: _Starts, floor: float
) -> _Starts:
    """SQUAREM's point ``t0 - 2 a r + a^2 v`` (r = t1 - t0, v = t2 - 2 t1 + t0, a = -|r|/|v|
    in [-_MAX_EXTRAPOLATION, -1], where a = -1 gives t2) in means, log variances and log
    probabilities."""
    t0, t1, t2 = (_unconstrained(p) for p in (origin, first, second))
    r, v = t1 - t0, t2 - 2.0 * t1 + t0
    r_norm, v_norm = np.linalg.norm(r, axis=1), np.linalg.norm(v, axis=1)
    alpha = np.where(v_norm > 0, -r_norm / np.where(v_norm > 0, v_norm, 1.0), -1.0)
    alpha = np.clip(alpha, -_MAX_EXTRAPOLATION, -1.0)[:, None]
    return _constrained(t0 - 2.0 * alpha * r + alpha * alpha * v, origin.means.shape[1], floor)


def _unconstrained(starts: _Starts) -> np.ndarray:
    """Each start as one free vector, shape (S, 2K + K^2 + K)."""
    tiny = np.finfo(float).tiny
    return np.concatenate(
        [
            starts.means,
            np.log(starts.variances),
            np.log(np.maximum(starts.transmat, tiny)).reshape(len(starts.means), -1),
            np.log(np.maximum(starts.startprob, tiny)),
        ],
        axis=1,
    )


def _constrained(theta: np.ndarray, k: int, floor: float) -> _Starts:
    """The parameters of free vectors: variances floored, probabilities by a softmax per row."""
    n = theta.shape[0]
    log_q = theta[:, 2 * k : 2 * k + k * k].reshape(n, k, k)
    log_p = theta[:, 2 * k + k * k :]
    return _Starts(
        startprob=_softmax(log_p),
        transmat=_softmax(log_q),
        means=theta[:, :k].copy(),
        variances=np.maximum(np.exp(theta[:, k : 2 * k]), floor),
    )


def _softmax(logits: np.ndarray) -> np.ndarray:
    """Normalised exponentials along the last axis."""
    weights = np.exp(logits - logits.max(axis=-1, keepdims=True))
    return weights / weights.sum(axis=-1, keepdims=True)


def _merge_duplicates(starts: _Starts, active: np.ndarray, merged_into: np.ndarray) -> np.ndarray:
    """Drop running starts that coincide with an earlier running start; returns the rest."""
    if active.size < 2:
        return active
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
