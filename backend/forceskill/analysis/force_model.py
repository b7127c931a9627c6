"""The elliptical-excision force model: a Gaussian HMM on the virtual velocity (thesis 5.3).

Each trial's incision forces are turned into virtual velocities by the Maxwell model
(:mod:`forceskill.analysis.maxwell`); a K-regime HMM with 1-D Gaussian emissions
``v ~ N(v_k, sigma_k^2)`` and transition matrix ``Q`` is fitted to all incisions of the trial
(one sequence per incision, Fig. 5.4b-c).

A single EM run from a random start finds local optima and differs from run to run, so the fit
here is deterministic multi-start EM: a k-means start, a quantile start, two narrow/wide starts
and seeded random starts, iterated together; the best log-likelihood of a non-degenerate start
is kept and regimes are ordered by mean (``L`` lowest, ``U`` highest). To spend no more time
than one published hmmlearn fit, starts that meet are followed once, starts trailing far behind
after a few iterations are stopped (both reported), and the forward-backward recursions are
hmmlearn's compiled kernels (those ``GaussianHMM`` uses) driven directly, so that all starts
share one emission evaluation and one vectorised M-step per iteration. The M-step is plain
maximum likelihood (hmmlearn adds a small variance prior), with a variance floor that flags
collapsing regimes.

Sequences are put in a canonical order before fitting, so the result does not depend on the
order in which incisions are given.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np
from hmmlearn import _hmmc
from hmmlearn.hmm import GaussianHMM
from sklearn.base import BaseEstimator
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted

from forceskill.analysis.maxwell import (
    DEFAULT_DAMPING,
    DEFAULT_STIFFNESS,
    simulate_force,
    virtual_velocity,
)

logger = logging.getLogger(__name__)

PUBLISHED_DT = 1.0 / 30.0  # the published 0.0333 s step (30 Hz)
PUBLISHED_WINDOW = 120  # first 4 s of each incision
_LOG_2PI = math.log(2.0 * math.pi)
_VARIANCE_FLOOR_RATIO = 1e-6  # variance floor relative to the data variance
_MIN_OCCUPANCY_RATIO = 0.005  # a regime holding less than this share of samples is "empty"
_SAME_OPTIMUM_RTOL = 1e-6  # starts whose log-likelihood agrees to this share reached the best
_MERGE_TOL = 1e-3  # running starts this close in (means, log variances, Q) follow one EM path


class InvalidProfilesError(ValueError):
    """Raised when incision profiles cannot be fitted; the message says what to change."""


class InvalidSettingsError(ValueError):
    """Raised when a hyperparameter of :class:`ForceModel` is out of range."""


def prepare_profiles(profiles: Any, window: int | None) -> np.ndarray:
    """Validate incision force profiles and crop them to the analysis window.

    Parameters
    ----------
    profiles : array-like, shape (n_incisions, n_samples), or a sequence of 1-D profiles
        Force per incision, aligned at onset.
    window : int or None
        Number of leading samples to keep (None keeps all).

    Returns
    -------
    ndarray, shape (n_incisions, window)

    Raises
    ------
    InvalidProfilesError
        Fewer than 2 incisions, profiles of unequal length, non-finite samples, a window longer
        than the profiles, or a constant profile (which has no dynamics to fit).
    """
    if isinstance(profiles, np.ndarray):
        if profiles.ndim != 2:
            raise InvalidProfilesError(
                f"profiles must be an (n_incisions, n_samples) array, got shape {profiles.shape}"
            )
        rows = list(profiles)
    else:
        try:
            rows = [np.asarray(p, dtype=float) for p in profiles]
        except (TypeError, ValueError) as error:
            raise InvalidProfilesError(f"profiles must be numeric sequences: {error}") from None
    if len(rows) < 2:
        raise InvalidProfilesError(
            f"a trial needs at least 2 incision profiles to fit, got {len(rows)}"
        )
    if any(np.ndim(r) != 1 for r in rows):
        raise InvalidProfilesError("each incision profile must be a 1-D sequence of samples")
    lengths = sorted({len(r) for r in rows})
    if len(lengths) > 1:
        raise InvalidProfilesError(
            f"incision profiles have unequal lengths {lengths}; crop or pad them to one length "
            "(the published analysis uses the first 120 samples)"
        )
    data = np.asarray(rows, dtype=float)
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        incision, sample = (int(i) for i in bad[0])
        raise InvalidProfilesError(
            f"{len(bad)} non-finite force samples (first: incision {incision}, sample {sample}); "
            "remove or repair them before fitting"
        )
    if window is not None:
        if data.shape[1] < window:
            raise InvalidProfilesError(
                f"profiles have {data.shape[1]} samples but the analysis window is {window}; "
                "pass a shorter window"
            )
        data = data[:, :window]
    if data.shape[1] < 3:
        raise InvalidProfilesError("profiles need at least 3 samples")
    constant = np.flatnonzero(np.ptp(data, axis=1) == 0)
    if constant.size:
        raise InvalidProfilesError(
            f"incision(s) {constant.tolist()} have a constant force profile in the analysis "
            "window (no cut was recorded); drop them"
        )
    return data


def canonical_order(sequences: np.ndarray) -> np.ndarray:
    """Indices sorting rows lexicographically, so fits ignore the incisions' input order.

    Parameters
    ----------
    sequences : ndarray, shape (n_sequences, n_samples)

    Returns
    -------
    ndarray of int, shape (n_sequences,)
    """
    return np.lexsort(sequences.T[::-1])


@dataclass(frozen=True)
class ForceModelFit:
    """A fitted excision force model and how it was obtained; JSON-safe via :meth:`to_dict`.

    Regimes are ordered by mean velocity (index 0 = ``L``, last = ``U``). ``transmat[i][j]`` is
    ``P(s_t = j | s_{t-1} = i)``, so for two regimes ``q12 = transmat[0][1]`` (L to U, a sudden
    rise) and ``q21 = transmat[1][0]`` (U to L, a sudden drop).
    """

    means: tuple[float, ...]
    variances: tuple[float, ...]
    transmat: tuple[tuple[float, ...], ...]
    startprob: tuple[float, ...]
    stationary: tuple[float, ...]
    dwell_time_s: tuple[float, ...]
    occupancy: tuple[float, ...]
    loglik: float
    loglik_per_sample: float
    bic: float
    n_samples: int
    n_sequences: int
    n_starts: int
    n_best: int
    n_screened: int
    start_logliks: tuple[float, ...]
    converged: bool
    n_iter_run: int
    degenerate: bool
    messages: tuple[str, ...]
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        return len(self.means)

    @property
    def stability(self) -> float:
        """Share of starts confirmed to reach the best optimum (screened starts count as not)."""
        return self.n_best / self.n_starts

    def _require_two_regimes(self) -> None:
        if self.n_states != 2:
            raise InvalidSettingsError(
                f"the L/U parameters exist only for 2 regimes, this fit has {self.n_states}"
            )

    @property
    def v_L(self) -> float:
        self._require_two_regimes()
        return self.means[0]

    @property
    def v_U(self) -> float:
        self._require_two_regimes()
        return self.means[1]

    @property
    def sigma2_L(self) -> float:
        self._require_two_regimes()
        return self.variances[0]

    @property
    def sigma2_U(self) -> float:
        self._require_two_regimes()
        return self.variances[1]

    def parameter_vector(self) -> np.ndarray:
        """``(v_L, v_U, sigma2_L, sigma2_U, q11, q12, q21, q22)``, shape ``(8,)`` (thesis 5.5)."""
        self._require_two_regimes()
        q = self.transmat
        return np.array(
            [*self.means, *self.variances, q[0][0], q[0][1], q[1][0], q[1][1]], dtype=float
        )

    def to_hmmlearn(self) -> GaussianHMM:
        """An hmmlearn ``GaussianHMM`` holding these parameters (for scoring or decoding)."""
        model = GaussianHMM(n_components=self.n_states, covariance_type="diag", init_params="")
        model.startprob_ = np.array(self.startprob)
        model.transmat_ = np.array(self.transmat)
        model.means_ = np.array(self.means)[:, None]
        model.covars_ = np.array(self.variances)[:, None]
        return model

    def to_dict(self) -> dict[str, Any]:
        """Plain floats, ints, strings and lists only (the services store it as JSON)."""
        data = asdict(self)
        for key, value in data.items():
            if isinstance(value, tuple):
                data[key] = [list(v) if isinstance(v, tuple) else v for v in value]
        data["settings"] = dict(self.settings)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ForceModelFit:
        """Inverse of :meth:`to_dict`."""
        values = dict(data)
        for key in ("means", "variances", "startprob", "stationary", "dwell_time_s", "occupancy"):
            values[key] = tuple(float(v) for v in values[key])
        values["start_logliks"] = tuple(float(v) for v in values["start_logliks"])
        values["transmat"] = tuple(tuple(float(v) for v in row) for row in values["transmat"])
        values["messages"] = tuple(values["messages"])
        values["settings"] = dict(values.get("settings", {}))
        return cls(**values)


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


def _initial_starts(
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
class _EMOutcome:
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
        occupancy >= np.maximum(1.0, _MIN_OCCUPANCY_RATIO * n_samples), axis=1
    )


def _multistart_em(
    sequences: np.ndarray,
    starts: _Starts,
    n_iter: int,
    tol: float,
    floor: float,
    screen_iter: int,
    screen_margin: float,
) -> _EMOutcome:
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
    return _EMOutcome(starts, loglik, occupancy, converged, screened, iterations, merged_into)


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
    names = _regime_names(len(variances))
    messages = []
    for j, name in enumerate(names):
        if variances[j] <= floor * (1.0 + 1e-9):
            messages.append(
                f"regime {name}: variance collapsed to the floor {floor:.3g} "
                "(the regime fits a few identical samples)"
            )
        if occupancy[j] < max(1.0, _MIN_OCCUPANCY_RATIO * n_samples):
            messages.append(
                f"regime {name} is empty: it explains {occupancy[j]:.2f} of {n_samples} samples"
            )
    return messages


def _regime_names(k: int) -> list[str]:
    return ["L", "U"] if k == 2 else [str(j + 1) for j in range(k)]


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
    starts = _initial_starts(sequences, n_states, n_starts, random_state, floor)
    outcome = _multistart_em(sequences, starts, n_iter, tol, floor, screen_iter, screen_margin)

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
    names = _regime_names(n_states)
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


@dataclass(frozen=True)
class SyntheticProfiles:
    """Profiles generated by a fitted model (Fig. 5.4d steps 4-6).

    ``states`` and ``velocity`` have shape (n_profiles, n_samples - 1); ``displacement`` and
    ``force`` have shape (n_profiles, n_samples).
    """

    states: np.ndarray
    velocity: np.ndarray
    displacement: np.ndarray
    force: np.ndarray


def sample_profiles(
    fit: ForceModelFit, n_profiles: int, n_samples: int | None = None, random_state: int = 0
) -> SyntheticProfiles:
    """Generate synthetic regimes, velocities, displacements and forces from a fit.

    Regimes follow the Markov chain ``(startprob, Q)``, velocities are ``N(v_k, sigma_k^2)`` and
    the force is the Maxwell forward simulation (5.3, 5.4) from rest.

    Parameters
    ----------
    fit : ForceModelFit
    n_profiles : int
    n_samples : int, optional
        Force samples per profile; defaults to the fit's window.
    random_state : int
        Seed; the same seed gives the same profiles.

    Returns
    -------
    SyntheticProfiles
    """
    if n_profiles < 1:
        raise InvalidSettingsError(f"n_profiles must be >= 1, got {n_profiles}")
    settings = fit.settings
    length = n_samples or int(fit.n_samples // fit.n_sequences) + 1
    if length < 2:
        raise InvalidSettingsError(f"n_samples must be >= 2, got {length}")
    rng = np.random.default_rng(random_state)
    cumulative = np.cumsum(np.array(fit.transmat), axis=1)
    start_cumulative = np.cumsum(fit.startprob)
    n_steps = length - 1
    states = np.empty((n_profiles, n_steps), dtype=int)
    draws = rng.random((n_profiles, n_steps))
    states[:, 0] = np.minimum(np.searchsorted(start_cumulative, draws[:, 0]), fit.n_states - 1)
    for t in range(1, n_steps):
        rows = cumulative[states[:, t - 1]]
        states[:, t] = np.minimum((rows < draws[:, t, None]).sum(axis=1), fit.n_states - 1)
    means = np.array(fit.means)[states]
    sd = np.sqrt(np.array(fit.variances))[states]
    velocity = means + sd * rng.standard_normal((n_profiles, n_steps))
    sim = simulate_force(velocity, settings["dt"], settings["stiffness"], settings["damping"])
    return SyntheticProfiles(states, velocity, sim.displacement, sim.force)


@dataclass(frozen=True)
class PredictiveCheck:
    """Posterior predictive check of the force envelope.

    ``band_coverage``: share of the observed mean +- SD band (summed over samples) covered by
    the synthetic mean +- SD band; ``range_coverage``: the same for the min-max envelopes;
    ``mean_inside``: share of samples where the observed mean lies inside the synthetic band.
    """

    band_coverage: float
    range_coverage: float
    mean_inside: float
    n_synthetic: int
    random_state: int

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _overlap_share(low: np.ndarray, high: np.ndarray, ref_low: np.ndarray, ref_high: np.ndarray):
    covered = np.clip(np.minimum(high, ref_high) - np.maximum(low, ref_low), 0.0, None)
    width = ref_high - ref_low
    total = float(width.sum())
    return float(covered.sum() / total) if total > 0 else 1.0


def predictive_check(
    fit: ForceModelFit, profiles: Any, n_synthetic: int = 200, random_state: int = 0
) -> PredictiveCheck:
    """How much of the observed force envelope the model's synthetic envelope covers.

    Parameters
    ----------
    fit : ForceModelFit
    profiles : array-like, shape (n_incisions, n_samples)
        The observed profiles the model was fitted to (cropped to the fit's window).
    n_synthetic : int
        Synthetic profiles drawn.
    random_state : int
        Seed of the draws.

    Returns
    -------
    PredictiveCheck
    """
    observed = prepare_profiles(profiles, fit.settings["window"])
    synthetic = sample_profiles(fit, n_synthetic, observed.shape[1], random_state).force
    obs_mean, obs_sd = observed.mean(axis=0), observed.std(axis=0)
    syn_mean, syn_sd = synthetic.mean(axis=0), synthetic.std(axis=0)
    band = _overlap_share(
        syn_mean - syn_sd, syn_mean + syn_sd, obs_mean - obs_sd, obs_mean + obs_sd
    )
    envelope = _overlap_share(
        synthetic.min(axis=0), synthetic.max(axis=0), observed.min(axis=0), observed.max(axis=0)
    )
    inside = np.mean((obs_mean >= syn_mean - syn_sd) & (obs_mean <= syn_mean + syn_sd))
    return PredictiveCheck(band, envelope, float(inside), n_synthetic, random_state)


class ForceModel(BaseEstimator):
    """scikit-learn style estimator around :func:`fit_force_model`.

    Parameters are those of :func:`fit_force_model`; they are stored untouched and validated
    in :meth:`fit`. After fitting: ``fit_`` (:class:`ForceModelFit`), ``means_``,
    ``variances_``, ``transmat_``, ``startprob_``.
    """

    def __init__(
        self,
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
    ) -> None:
        self.n_states = n_states
        self.window = window
        self.dt = dt
        self.stiffness = stiffness
        self.damping = damping
        self.n_starts = n_starts
        self.n_iter = n_iter
        self.tol = tol
        self.screen_iter = screen_iter
        self.screen_margin = screen_margin
        self.random_state = random_state

    def fit(self, profiles: Any, y: None = None) -> ForceModel:
        """Fit to one trial's profiles, shape (n_incisions, n_samples); returns self."""
        self.fit_ = fit_force_model(profiles, **self.get_params())
        self.means_ = np.array(self.fit_.means)
        self.variances_ = np.array(self.fit_.variances)
        self.transmat_ = np.array(self.fit_.transmat)
        self.startprob_ = np.array(self.fit_.startprob)
        return self

    def score(self, profiles: Any, y: None = None) -> float:
        """Log-likelihood per sample of other profiles of the same length under the fit."""
        check_is_fitted(self, "fit_")
        force = prepare_profiles(profiles, self.window)
        velocity = virtual_velocity(force, self.dt, self.stiffness, self.damping)
        model = self.fit_.to_hmmlearn()
        lengths = [velocity.shape[1]] * velocity.shape[0]
        return float(model.score(velocity.reshape(-1, 1), lengths) / velocity.size)

    def sample(
        self, n_profiles: int, n_samples: int | None = None, random_state: int = 0
    ) -> SyntheticProfiles:
        """Synthetic profiles from the fitted model, see :func:`sample_profiles`."""
        check_is_fitted(self, "fit_")
        return sample_profiles(self.fit_, n_profiles, n_samples, random_state)
