"""Bayesian optimisation of the sawing parameter rho (thesis 6.3.3).

A Gaussian process with a Matern kernel (6.6, 6.8; nu = 2.5, l = 1) models the objective
``g(rho)`` over [1, 10]; the next rho maximises expected improvement with exploration
``epsilon`` (6.7) on a dense grid. :class:`BayesianOptimiser` is an ask/tell loop whose whole
state is a JSON-safe dict, so a service can store a study in a database and resume it after a
restart with identical next suggestions. Objectives are plain callables ``rho -> float``; the
helpers at the end compose them from feature functions supplied by the caller (this package
does not import the force model).

Notation: ``m(rho)`` and ``sigma(rho)`` are the posterior mean and standard deviation, ``rho+``
the best observation so far.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.special import gamma, kv
from scipy.stats import norm

STATE_FORMAT = "forceskill.robot.bayesopt/1"
EPSILON_UNITS = ("standardised", "raw")

Objective = Callable[[float], float]
FeatureFunction = Callable[[float], Mapping[str, float]]


class BayesOptError(ValueError):
    """Invalid optimiser settings, observation or stored state."""


def matern_kernel(
    a: np.ndarray, b: np.ndarray, nu: float = 2.5, length_scale: float = 1.0
) -> np.ndarray:
    """Matern covariance (6.8) between 1-D point sets.

    Closed forms for nu in {0.5, 1.5, 2.5}; the Bessel-function form otherwise.

    Parameters
    ----------
    a : ndarray, shape (n,)
    b : ndarray, shape (m,)

    Returns
    -------
    ndarray, shape (n, m)
        Unit-variance covariances, 1 on the diagonal of ``matern_kernel(a, a)``.
    """
    r = np.abs(np.asarray(a, dtype=float)[:, None] - np.asarray(b, dtype=float)[None, :])
    scaled = math.sqrt(2 * nu) * r / length_scale
    if nu == 0.5:
        return np.exp(-scaled)
    if nu == 1.5:
        return (1 + scaled) * np.exp(-scaled)
    if nu == 2.5:
        return (1 + scaled + scaled**2 / 3) * np.exp(-scaled)
    with np.errstate(invalid="ignore"):
        value = (2 ** (1 - nu) / gamma(nu)) * scaled**nu * kv(nu, scaled)
    return np.where(r == 0, 1.0, value)


def expected_improvement(
    mean: np.ndarray, std: np.ndarray, best: float, epsilon: float
) -> np.ndarray:
    """Expected improvement (6.7) of a maximisation problem.

    ``alpha = (m - g(rho+) - eps) Phi(Z) + sigma phi(Z)`` with ``Z = (m - g(rho+) - eps) / sigma``,
    and ``alpha = max(m - g(rho+) - eps, 0)`` where ``sigma = 0`` (there ``Z = 0`` in the thesis'
    notation and the ``sigma phi`` term vanishes).

    Parameters
    ----------
    mean, std : ndarray, shape (n,)
        Posterior mean and standard deviation.
    best : float
        ``g(rho+)``, the best observed value.
    epsilon : float
        Exploration margin, same units as ``mean``.
    """
    improvement = mean - best - epsilon
    safe_std = np.where(std > 0, std, 1.0)
    z = np.where(std > 0, improvement / safe_std, 0.0)
    ei = improvement * norm.cdf(z) + std * norm.pdf(z)
    return np.where(std > 0, ei, np.maximum(improvement, 0.0))


@dataclass(frozen=True)
class BayesOptSettings:
    """Settings of a rho optimisation study (thesis values where the thesis gives them).

    Attributes
    ----------
    bounds : tuple of float
        Search interval of rho.
    grid_size : int
        Points of the dense grid on which expected improvement is maximised.
    n_initial : int
        Size of the initial design: a Latin hypercube on the grid drawn with the study's seed
        (one point per equal stratum of the interval), unless ``initial_rhos`` is given (the
        thesis starts from rho = 1 alone).
    initial_rhos : tuple of float, optional
        Explicit initial design.
    nu, length_scale : float
        Matern kernel hyperparameters (thesis: 2.5 and 1).
    epsilon : float
        Exploration margin of (6.7), in the unit ``epsilon_units`` names.
    epsilon_units : {"standardised", "raw"}
        "standardised" (forceskill's default, a departure): epsilon is in units of the
        observations' standard deviation, so one setting fits every objective; "raw" (the
        thesis): epsilon is in the objective's own units (the thesis used epsilon = 2).
    noise_variance : float
        Observation noise of the GP on the standardised scale (the objective is noisy).

    :meth:`thesis` gives the thesis' settings (start at rho = 1, epsilon = 2 raw); the defaults
    are forceskill's documented departures (a 3-point Latin hypercube start, epsilon = 0.01
    standardised: with the thesis' margin the objective's units decide how greedy BO is).
    """

    bounds: tuple[float, float] = (1.0, 10.0)
    grid_size: int = 91
    n_initial: int = 3
    initial_rhos: tuple[float, ...] | None = None
    nu: float = 2.5
    length_scale: float = 1.0
    epsilon: float = 0.01
    epsilon_units: str = "standardised"
    noise_variance: float = 1e-3

    @classmethod
    def thesis(cls, **overrides: Any) -> BayesOptSettings:
        """The thesis' settings (6.3.3, 6.4): start at rho = 1 alone, epsilon = 2 in raw units."""
        values = {"n_initial": 1, "initial_rhos": (1.0,), "epsilon": 2.0, "epsilon_units": "raw"}
        return cls(**(values | overrides))

    def __post_init__(self) -> None:
        low, high = (float(v) for v in self.bounds)
        if not (np.isfinite(low) and np.isfinite(high) and low < high):
            raise BayesOptError(f"bounds must be finite with low < high, got {self.bounds}")
        object.__setattr__(self, "bounds", (low, high))
        if self.grid_size < 2:
            raise BayesOptError(f"grid_size must be at least 2, got {self.grid_size}")
        if self.n_initial < 1:
            raise BayesOptError(f"n_initial must be at least 1, got {self.n_initial}")
        if self.initial_rhos is not None:
            rhos = tuple(float(r) for r in self.initial_rhos)
            if not rhos or any(not low <= r <= high for r in rhos):
                raise BayesOptError(f"initial_rhos must be non-empty and within {self.bounds}")
            object.__setattr__(self, "initial_rhos", rhos)
        if not (self.nu > 0 and self.length_scale > 0):
            raise BayesOptError("nu and length_scale must be positive")
        if not (self.epsilon >= 0 and self.noise_variance > 0):
            raise BayesOptError("epsilon must be >= 0 and noise_variance > 0")
        if self.epsilon_units not in EPSILON_UNITS:
            raise BayesOptError(
                f"epsilon_units must be one of {EPSILON_UNITS}, got {self.epsilon_units!r}"
            )

    @property
    def grid(self) -> np.ndarray:
        """The dense rho grid, shape (grid_size,)."""
        return np.linspace(*self.bounds, self.grid_size)

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe representation."""
        data = asdict(self)
        data["bounds"] = list(self.bounds)
        data["initial_rhos"] = None if self.initial_rhos is None else list(self.initial_rhos)
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> BayesOptSettings:
        """Inverse of :meth:`to_dict`."""
        try:
            values = dict(data)
            values["bounds"] = tuple(values["bounds"])
            if values.get("initial_rhos") is not None:
                values["initial_rhos"] = tuple(values["initial_rhos"])
            return cls(**values)
        except (KeyError, TypeError) as error:
            raise BayesOptError(f"malformed optimiser settings: {error}") from error


@dataclass(frozen=True)
class Posterior:
    """GP posterior and acquisition on the grid after some observations (Fig. 6.4 / 6.5).

    Attributes
    ----------
    iteration : int
        Number of observations the posterior is conditioned on.
    grid, mean, lower, upper, acquisition : ndarray, shape (grid_size,)
        rho grid, posterior mean, 95 % band (mean -/+ 1.96 sd), expected improvement.
    rhos, values : ndarray, shape (iteration,)
        The observations.
    next_rho : float
        The rho chosen next, and ``chosen_by`` how ("initial design" or "expected
        improvement").
    best_rho, best_value : float
        Best observation so far.
    """

    iteration: int
    grid: np.ndarray
    mean: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    acquisition: np.ndarray
    rhos: np.ndarray
    values: np.ndarray
    next_rho: float
    chosen_by: str
    best_rho: float
    best_value: float


def _gp_posterior(
    rhos: np.ndarray, values: np.ndarray, grid: np.ndarray, settings: BayesOptSettings
) -> tuple[np.ndarray, np.ndarray, float]:
    """GP mean and sd on ``grid`` (original units) and the observations' scale (6.6)."""
    offset = float(values.mean())
    scale = float(values.std()) if len(values) > 1 and values.std() > 0 else 1.0
    standard = (values - offset) / scale
    kernel = matern_kernel(rhos, rhos, settings.nu, settings.length_scale)
    kernel[np.diag_indices_from(kernel)] += settings.noise_variance
    chol = np.linalg.cholesky(kernel)
    alpha = np.linalg.solve(chol.T, np.linalg.solve(chol, standard))
    cross = matern_kernel(rhos, grid, settings.nu, settings.length_scale)
    mean = cross.T @ alpha
    v = np.linalg.solve(chol, cross)
    variance = np.clip(1.0 - np.sum(v**2, axis=0), 0.0, None)
    return offset + scale * mean, scale * np.sqrt(variance), scale


def _latin_hypercube(grid: np.ndarray, count: int, seed: int) -> list[float]:
    """``count`` grid points, one drawn uniformly from each of ``count`` equal strata, shuffled.

    A one-dimensional Latin hypercube: the initial points never cluster, whatever the seed.
    """
    rng = np.random.default_rng(seed)
    strata = np.array_split(np.arange(len(grid)), min(count, len(grid)))
    design = [float(grid[rng.choice(stratum)]) for stratum in strata]
    return [design[i] for i in rng.permutation(len(design))]


class BayesianOptimiser:
    """Ask/tell Bayesian optimiser of rho, maximising the objective (6.6-6.8).

    All randomness (the initial design) is drawn once from ``seed`` when the study starts and
    stored in the state; suggestions after that are a deterministic function of the
    observations, so a study restored from :meth:`state` asks exactly what the original would.

    Parameters
    ----------
    settings : BayesOptSettings, optional
    seed : int
        Seed of the initial design.
    """

    def __init__(self, settings: BayesOptSettings | None = None, seed: int = 0) -> None:
        self.settings = settings or BayesOptSettings()
        self.seed = int(seed)
        if self.settings.initial_rhos is not None:
            design = list(self.settings.initial_rhos)
        else:
            design = _latin_hypercube(self.settings.grid, self.settings.n_initial, self.seed)
        self._initial_design = design
        self._rhos: list[float] = []
        self._values: list[float] = []
        self._pending: float | None = None

    @property
    def iteration(self) -> int:
        """Number of observations told so far."""
        return len(self._rhos)

    @property
    def observations(self) -> tuple[np.ndarray, np.ndarray]:
        """Observed rhos and values, each shape (iteration,)."""
        return np.array(self._rhos), np.array(self._values)

    @property
    def best(self) -> tuple[float, float]:
        """``(rho+, g(rho+))``, the best observation; raises if there is none."""
        if not self._values:
            raise BayesOptError("no observations yet; tell the optimiser a result first")
        index = int(np.argmax(self._values))
        return self._rhos[index], self._values[index]

    def _snapshot(self, count: int) -> Posterior:
        rhos = np.array(self._rhos[:count])
        values = np.array(self._values[:count])
        grid = self.settings.grid
        if count:
            mean, std, scale = _gp_posterior(rhos, values, grid, self.settings)
            best_index = int(np.argmax(values))
            best_rho, best_value = float(rhos[best_index]), float(values[best_index])
            margin = self.settings.epsilon
            if self.settings.epsilon_units == "standardised":
                margin *= scale
            acquisition = expected_improvement(mean, std, best_value, margin)
        else:
            mean, std = np.zeros_like(grid), np.ones_like(grid)
            acquisition = np.zeros_like(grid)
            best_rho = best_value = float("nan")
        if count < len(self._initial_design):
            next_rho, chosen_by = self._initial_design[count], "initial design"
        else:
            next_rho, chosen_by = float(grid[int(np.argmax(acquisition))]), "expected improvement"
        return Posterior(
            iteration=count,
            grid=grid,
            mean=mean,
            lower=mean - 1.96 * std,
            upper=mean + 1.96 * std,
            acquisition=acquisition,
            rhos=rhos,
            values=values,
            next_rho=next_rho,
            chosen_by=chosen_by,
            best_rho=best_rho,
            best_value=best_value,
        )

    def posterior(self) -> Posterior:
        """Posterior, acquisition and next choice given all observations so far."""
        return self._snapshot(self.iteration)

    def history(self) -> list[Posterior]:
        """One :class:`Posterior` per iteration, from 1 observation to all (for plotting)."""
        return [self._snapshot(count) for count in range(1, self.iteration + 1)]

    def ask(self) -> float:
        """The next rho to evaluate; asking again before :meth:`tell` repeats it."""
        if self._pending is None:
            self._pending = self._snapshot(self.iteration).next_rho
        return self._pending

    def tell(self, rho: float, value: float) -> None:
        """Record the objective ``value`` observed at ``rho`` (need not be the asked rho)."""
        rho, value = float(rho), float(value)
        low, high = self.settings.bounds
        if not (np.isfinite(rho) and low <= rho <= high):
            raise BayesOptError(f"rho must lie in [{low:g}, {high:g}], got {rho}")
        if not np.isfinite(value):
            raise BayesOptError(f"objective value must be finite, got {value}")
        self._rhos.append(rho)
        self._values.append(value)
        self._pending = None

    def state(self) -> dict[str, Any]:
        """The full optimiser state as a JSON-safe dict (see :meth:`from_state`)."""
        return {
            "format": STATE_FORMAT,
            "settings": self.settings.to_dict(),
            "seed": self.seed,
            "initial_design": list(self._initial_design),
            "iteration": self.iteration,
            "observations": [[r, v] for r, v in zip(self._rhos, self._values, strict=True)],
            "pending": self._pending,
        }

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> BayesianOptimiser:
        """Restore an optimiser from :meth:`state`; it continues exactly where it stopped."""
        if state.get("format") != STATE_FORMAT:
            raise BayesOptError(
                f"unknown optimiser state format {state.get('format')!r}, expected {STATE_FORMAT}"
            )
        try:
            optimiser = cls(BayesOptSettings.from_dict(state["settings"]), int(state["seed"]))
            optimiser._initial_design = [float(r) for r in state["initial_design"]]
            for rho, value in state["observations"]:
                optimiser.tell(rho, value)
            iteration, pending = int(state["iteration"]), state["pending"]
            pending = None if pending is None else float(pending)
        except (KeyError, TypeError, ValueError) as error:
            raise BayesOptError(f"malformed optimiser state: {error}") from error
        if iteration != optimiser.iteration:
            raise BayesOptError(
                f"state says iteration {iteration} but holds {optimiser.iteration} observations"
            )
        low, high = optimiser.settings.bounds
        if pending is not None and not low <= pending <= high:
            raise BayesOptError(f"pending rho {pending} lies outside [{low:g}, {high:g}]")
        optimiser._pending = pending
        return optimiser


@dataclass(frozen=True)
class StudyResult:
    """Outcome of a simulated study: best rho, all observations and the final state."""

    best_rho: float
    best_value: float
    rhos: np.ndarray
    values: np.ndarray
    state: dict[str, Any] = field(repr=False)


def run_study(
    objective: Objective,
    n_iter: int = 6,
    seed: int = 0,
    settings: BayesOptSettings | None = None,
) -> StudyResult:
    """Run ``n_iter`` ask/evaluate/tell rounds (initial design included) against ``objective``."""
    if n_iter < 1:
        raise BayesOptError(f"n_iter must be at least 1, got {n_iter}")
    optimiser = BayesianOptimiser(settings, seed)
    for _ in range(n_iter):
        rho = optimiser.ask()
        optimiser.tell(rho, objective(rho))
    best_rho, best_value = optimiser.best
    rhos, values = optimiser.observations
    return StudyResult(best_rho, best_value, rhos, values, optimiser.state())


def feature_objective(features_of: FeatureFunction, feature: str) -> Objective:
    """Objective: one named feature (e.g. ``"Smoothness"``) of the forces produced at rho."""

    def objective(rho: float) -> float:
        features = features_of(rho)
        if feature not in features:
            raise BayesOptError(f"feature {feature!r} not among {sorted(features)}")
        return float(features[feature])

    return objective


def expert_score_objective(
    features_of: FeatureFunction, predict_score: Callable[[Mapping[str, float]], float]
) -> Objective:
    """Objective: an expert score predicted from the features at rho (e.g. 1-NN, 6.3.2)."""

    def objective(rho: float) -> float:
        return float(predict_score(features_of(rho)))

    return objective


def similarity_objective(
    features_of: FeatureFunction,
    target: Mapping[str, float],
    names: Sequence[str] | None = None,
) -> Objective:
    """Objective: negative Euclidean distance between the features at rho and ``target``.

    ``names`` selects the features compared (default: all keys of ``target``); maximising it
    aligns the robot's forces with, for example, a chosen subject's features.
    """
    keys = list(names if names is not None else target)
    if not keys:
        raise BayesOptError("similarity needs at least one feature name")
    missing = [k for k in keys if k not in target]
    if missing:
        raise BayesOptError(f"target lacks features {missing}")
    reference = np.array([float(target[k]) for k in keys])

    def objective(rho: float) -> float:
        features = features_of(rho)
        absent = [k for k in keys if k not in features]
        if absent:
            raise BayesOptError(f"features at rho={rho} lack {absent}")
        values = np.array([float(features[k]) for k in keys])
        return -float(np.linalg.norm(values - reference))

    return objective
