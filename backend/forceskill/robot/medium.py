"""Torque-based medium classification and uncertainty-driven DMP correction (chapter 3).

A logistic regression (3.3, 3.4; L2 penalty chosen by 10-fold cross-validation over traces)
maps a joint-torque snapshot plus its time index to ``Pr(m, t)``, the probability that the blade
is in the stiff medium ``m``. The correction law (3.1, 3.2) shifts the nominal DMP path,
``y'_t = y_t + K_t (Pr(m, t) - 0.5)``, so the blade is steered towards where the classifier is
least certain: the boundary between the media.

The thesis ran this on a PR2 scooping grapefruit (50 % open-loop against 72 % closed-loop
success). :class:`TwoMediumSimulator` is a SIMULATOR standing in for that robot so the whole
loop runs here: a planar cut along a circular arc whose true boundary (pulp inside, stiffer
peel outside) is a randomly perturbed circle, joint torques from a fixed arm Jacobian times a
contact force that depends on which medium the blade is in, plus sensor noise. Its numbers are
not the thesis' measurements.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.stats import binomtest
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import GridSearchCV, StratifiedGroupKFold, cross_val_predict
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler

from forceskill.robot.dmp import DiscreteDMP

logger = logging.getLogger(__name__)


class MediumError(ValueError):
    """Unusable data or settings for the medium classifier or its experiment."""


def snapshot_features(torques: np.ndarray, time_index: np.ndarray) -> np.ndarray:
    """Classifier input: torque snapshot plus time index (8 values for a 7-joint arm).

    Parameters
    ----------
    torques : ndarray, shape (n, n_joints)
    time_index : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (n, n_joints + 1)
    """
    return np.column_stack([np.asarray(torques, dtype=float), np.asarray(time_index, dtype=float)])


class MediumClassifier:
    """Logistic regression of torque snapshots into two media (3.3, 3.4).

    Every snapshot of a trace carries the trace's label, as in the thesis (a noisy labelling
    that keeps the model from being over-confident). Cross-validation folds are whole traces.

    Parameters
    ----------
    n_folds : int
        Folds of the cross-validation that picks the L2 strength.
    n_strengths : int
        Number of inverse regularisation strengths ``C`` tried (log-spaced 1e-4 .. 1e4).

    Attributes
    ----------
    model_ : sklearn Pipeline
        Standardisation then logistic regression with the selected ``C``.
    C_ : float
    validation_confusion_ : ndarray, shape (2, 2)
        Cross-validated confusion matrix (rows actual 0/1, columns predicted 0/1), the
        validation half of Table 3.1.
    """

    def __init__(self, n_folds: int = 10, n_strengths: int = 9) -> None:
        self.n_folds = n_folds
        self.n_strengths = n_strengths

    def fit(self, torques: np.ndarray, labels: np.ndarray) -> MediumClassifier:
        """Fit on traces.

        Parameters
        ----------
        torques : ndarray, shape (n_traces, n_steps, n_joints)
        labels : ndarray, shape (n_traces,)
            1 for the stiff medium (the trace ended in it), 0 otherwise.

        Returns
        -------
        self
        """
        torques = np.asarray(torques, dtype=float)
        labels = np.asarray(labels)
        if torques.ndim != 3 or labels.shape != (torques.shape[0],):
            raise MediumError(
                f"expected torques (n_traces, n_steps, n_joints) and labels (n_traces,), "
                f"got {torques.shape} and {labels.shape}"
            )
        if not np.all(np.isfinite(torques)):
            raise MediumError("torques contain NaN or infinite values")
        if set(np.unique(labels).tolist()) != {0, 1}:
            raise MediumError("labels must contain both classes 0 and 1")
        if min(np.bincount(labels.astype(int))) < self.n_folds:
            raise MediumError(f"each class needs at least n_folds={self.n_folds} traces")
        n_traces, n_steps, n_joints = torques.shape
        x = snapshot_features(torques.reshape(-1, n_joints), np.tile(np.arange(n_steps), n_traces))
        y = np.repeat(labels.astype(int), n_steps)
        groups = np.repeat(np.arange(n_traces), n_steps)
        splitter = StratifiedGroupKFold(n_splits=self.n_folds, shuffle=True, random_state=0)
        folds = list(splitter.split(x, y, groups))
        search = GridSearchCV(
            make_pipeline(StandardScaler(), LogisticRegression(solver="newton-cholesky")),
            {"logisticregression__C": np.logspace(-4, 4, self.n_strengths)},
            cv=folds,
            scoring="neg_log_loss",
        ).fit(x, y)
        self.C_ = float(search.best_params_["logisticregression__C"])
        self.model_: Pipeline = make_pipeline(
            StandardScaler(), LogisticRegression(C=self.C_, solver="newton-cholesky")
        )
        predicted = cross_val_predict(self.model_, x, y, cv=folds)
        self.validation_confusion_ = np.array(
            [[np.sum((y == a) & (predicted == p)) for p in (0, 1)] for a in (0, 1)]
        )
        self.model_.fit(x, y)
        self.n_joints_ = n_joints
        return self

    def probability(self, torques: np.ndarray, time_index: np.ndarray) -> np.ndarray:
        """``Pr(m, t)`` of the stiff medium for snapshots.

        Parameters
        ----------
        torques : ndarray, shape (n, n_joints)
        time_index : ndarray, shape (n,)

        Returns
        -------
        ndarray, shape (n,)
        """
        if not hasattr(self, "model_"):
            raise MediumError("the classifier is not fitted yet; call fit first")
        torques = np.atleast_2d(np.asarray(torques, dtype=float))
        if torques.shape[1] != self.n_joints_:
            raise MediumError(
                f"expected {self.n_joints_} torques per snapshot, got {torques.shape[1]}"
            )
        time_index = np.broadcast_to(np.asarray(time_index, dtype=float), (torques.shape[0],))
        return self.model_.predict_proba(snapshot_features(torques, time_index))[:, 1]


def corrected_position(
    nominal: np.ndarray, gain: np.ndarray, probability: np.ndarray
) -> np.ndarray:
    """Correction law ``y'_t = y_t + K_t (Pr(m, t) - 0.5)`` (3.1, 3.2).

    ``Pr - 0.5`` is a scalar, so ``K_t`` acts as a vector: the correction direction scaled by
    the gain (0.01 m in the thesis, pointing away from the stiff medium).

    Parameters
    ----------
    nominal : ndarray, shape (..., d)
        Nominal DMP positions ``y_t``.
    gain : ndarray, shape (..., d)
        ``K_t``.
    probability : ndarray, shape (...)
        ``Pr(m, t)``.

    Returns
    -------
    ndarray, shape (..., d)
    """
    error = np.asarray(probability, dtype=float)[..., None] - 0.5
    return np.asarray(nominal, dtype=float) + np.asarray(gain, dtype=float) * error


@dataclass(frozen=True)
class SimulatorSettings:
    """Geometry (metres), mechanics (newtons) and noise of the two-medium SIMULATOR.

    The cut runs along the lower half circle around the fruit centre, from angle pi to 0 (path
    phase ``s = 1 - theta / pi`` from 0 to 1). The true boundary radius is
    ``radius + b0 s + b1 sin(pi s) + b2 sin(2 pi s)`` with ``b_i ~ N(0, boundary_sd[i])`` per
    trial: the cut starts on the boundary (the knife is placed at the interface, 3.4.4) and the
    boundary's course after that is uncertain. Outside it is the stiffer medium. The arm's
    compliance low-passes the commanded correction (fraction ``compliance`` per step).
    """

    radius: float = 0.05
    nominal_inset: float = 0.0
    boundary_sd: tuple[float, float, float] = (0.004, 0.003, 0.002)
    stuck_depth: float = 0.003
    max_mean_gap: float = 0.006
    n_steps: int = 24
    n_joints: int = 7
    soft_drag: float = 2.0
    stiff_drag: float = 6.0
    stiff_stiffness: float = 4000.0
    transition_width: float = 0.0015
    stiffness_sd: float = 0.2
    torque_noise: float = 0.3
    gain: float = 0.01
    compliance: float = 0.2


@dataclass(frozen=True)
class CutOutcome:
    """Result of cutting a batch of trials.

    Attributes
    ----------
    positions : ndarray, shape (n_trials, n_steps, 2)
    depth : ndarray, shape (n_trials, n_steps)
        Signed depth into the stiff medium, metres (negative: in the soft medium).
    torques : ndarray, shape (n_trials, n_steps, n_joints)
    stuck : ndarray of bool, shape (n_trials,)
        The blade went deeper than ``stuck_depth`` into the stiff medium.
    success : ndarray of bool, shape (n_trials,)
        Not stuck and the mean gap to the boundary at most ``max_mean_gap``.
    """

    positions: np.ndarray
    depth: np.ndarray
    torques: np.ndarray
    stuck: np.ndarray
    success: np.ndarray


class TwoMediumSimulator:
    """SIMULATED planar cut between a soft and a stiff medium (stand-in for the PR2 testbed).

    Parameters
    ----------
    settings : SimulatorSettings
    random_state : int
        Seeds the arm Jacobian; trials draw from the generator passed to each call.
    """

    def __init__(self, settings: SimulatorSettings | None = None, random_state: int = 0) -> None:
        self.settings = settings or SimulatorSettings()
        rng = np.random.default_rng(random_state)
        joints = self.settings.n_joints
        self._jacobian_terms = (
            rng.normal(scale=0.3, size=(3, 2, joints)) * np.array([1.0, 0.3, 0.3])[:, None, None]
        )
        self._gravity = rng.normal(scale=2.0, size=(2, joints))
        self.phase = np.linspace(0.0, 1.0, self.settings.n_steps)
        self.theta = np.pi * (1.0 - self.phase)
        self.nominal = self._nominal_path()

    def _nominal_path(self) -> np.ndarray:
        """Nominal path from a DMP fitted to the prior boundary minus the inset, (n_steps, 2)."""
        s = self.settings
        t = np.linspace(0.0, 1.0, 201)
        theta = np.pi * (1.0 - t)
        radius = s.radius - s.nominal_inset
        demo = radius * np.column_stack([np.cos(theta), -np.sin(theta)])
        rollout = DiscreteDMP(n_basis=30).fit([(t, demo)]).rollout(dt=0.001)
        return np.stack(
            [np.interp(self.phase, rollout.t, rollout.position[:, i]) for i in range(2)], axis=1
        )

    def sample_boundaries(self, n_trials: int, rng: np.random.Generator) -> np.ndarray:
        """Boundary coefficients ``(b0, b1, b2)`` per trial, shape (n_trials, 3)."""
        return rng.normal(size=(n_trials, 3)) * np.asarray(self.settings.boundary_sd)

    def boundary_radius(self, coefficients: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """True boundary radius of each trial at its angle ``theta``, shape (n_trials,)."""
        b = np.asarray(coefficients)
        s = 1.0 - theta / np.pi
        return (
            self.settings.radius
            + b[:, 0] * s
            + b[:, 1] * np.sin(np.pi * s)
            + b[:, 2] * np.sin(2.0 * np.pi * s)
        )

    def correction_gain(self) -> np.ndarray:
        """``K_t``: towards the centre (away from the stiff medium), shape (n_steps, 2)."""
        inward = -self.nominal / np.linalg.norm(self.nominal, axis=1, keepdims=True)
        return self.settings.gain * inward

    def sense(
        self,
        positions: np.ndarray,
        step: int,
        coefficients: np.ndarray,
        stiffness: np.ndarray,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Depth into the stiff medium and joint torques at one step.

        Parameters
        ----------
        positions : ndarray, shape (n_trials, 2)
        step : int
        coefficients : ndarray, shape (n_trials, 3)
        stiffness : ndarray, shape (n_trials,)
            Per-trial multiplier of the stiff medium's resistance.

        Returns
        -------
        depth : ndarray, shape (n_trials,)
        torques : ndarray, shape (n_trials, n_joints)
        """
        s = self.settings
        radius = np.linalg.norm(positions, axis=1)
        theta = np.arctan2(-positions[:, 1], positions[:, 0])
        # the cut lies below the centre; points a hair above it belong to its ends
        theta = np.clip(np.where(theta < -0.5 * np.pi, theta + 2.0 * np.pi, theta), 0.0, np.pi)
        depth = radius - self.boundary_radius(coefficients, theta)
        blend = 1.0 / (1.0 + np.exp(-depth / s.transition_width))
        outward = positions / radius[:, None]
        motion = np.column_stack([-outward[:, 1], outward[:, 0]])
        drag = s.soft_drag + (s.stiff_drag - s.soft_drag) * blend * stiffness
        push = (
            s.stiff_stiffness
            * s.transition_width
            * np.logaddexp(0.0, depth / s.transition_width)
            * stiffness
        )
        force = -drag[:, None] * motion - push[:, None] * outward
        angle = self.theta[step]
        jacobian = (
            self._jacobian_terms[0]
            + np.cos(angle) * self._jacobian_terms[1]
            + np.sin(angle) * self._jacobian_terms[2]
        )
        gravity = np.cos(angle) * self._gravity[0] + np.sin(angle) * self._gravity[1]
        torques = (
            force @ jacobian
            + gravity
            + rng.normal(scale=s.torque_noise, size=(len(depth), s.n_joints))
        )
        return depth, torques

    def cut(
        self,
        coefficients: np.ndarray,
        rng: np.random.Generator,
        classifier: MediumClassifier | None = None,
    ) -> CutOutcome:
        """Run one trial per boundary, open loop or closed loop.

        Open loop follows the nominal DMP path. Closed loop commands (3.2) at every step with the
        probability from the previous step's torques (the first step is uncorrected); the arm's
        compliance lets the blade follow the commanded offset by ``compliance`` per step.

        Parameters
        ----------
        coefficients : ndarray, shape (n_trials, 3)
        rng : numpy Generator
            Draws the per-trial stiffness and the torque noise.
        classifier : MediumClassifier, optional
            Closes the loop when given.

        Returns
        -------
        CutOutcome
        """
        s = self.settings
        n_trials = coefficients.shape[0]
        stiffness = np.exp(rng.normal(scale=s.stiffness_sd, size=n_trials))
        gain = self.correction_gain()
        positions = np.empty((n_trials, s.n_steps, 2))
        depth = np.empty((n_trials, s.n_steps))
        torques = np.empty((n_trials, s.n_steps, s.n_joints))
        probability = np.full(n_trials, 0.5)
        offset = np.zeros((n_trials, 2))
        for step in range(s.n_steps):
            command = corrected_position(self.nominal[step], gain[step], probability)
            offset += s.compliance * (command - self.nominal[step] - offset)
            positions[:, step] = self.nominal[step] + offset
            depth[:, step], torques[:, step] = self.sense(
                positions[:, step], step, coefficients, stiffness, rng
            )
            if classifier is not None:
                probability = classifier.probability(torques[:, step], np.full(n_trials, step))
        stuck = np.any(depth > s.stuck_depth, axis=1)
        success = ~stuck & (np.mean(-depth, axis=1) <= s.max_mean_gap)
        return CutOutcome(positions, depth, torques, stuck, success)


def _wilson(successes: int, n: int, confidence: float) -> tuple[float, float]:
    interval = binomtest(successes, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(interval.low), float(interval.high)


@dataclass(frozen=True)
class MediumExperimentResult:
    """Open- against closed-loop success on the same simulated boundaries.

    Attributes
    ----------
    n_boundaries : int
    open_loop_successes, closed_loop_successes : int
    open_loop_ci, closed_loop_ci : (float, float)
        Wilson score intervals of the success rates.
    only_closed_succeeded, only_open_succeeded : int
        Discordant pairs; ``paired_p_value`` is the exact McNemar test on them.
    n_training_traces : int
    training_stuck_fraction : float
    classifier_C : float
    validation_confusion : ndarray, shape (2, 2)
    """

    n_boundaries: int
    open_loop_successes: int
    closed_loop_successes: int
    open_loop_ci: tuple[float, float]
    closed_loop_ci: tuple[float, float]
    only_closed_succeeded: int
    only_open_succeeded: int
    paired_p_value: float
    n_training_traces: int
    training_stuck_fraction: float
    classifier_C: float
    validation_confusion: np.ndarray

    @property
    def open_loop_rate(self) -> float:
        return self.open_loop_successes / self.n_boundaries

    @property
    def closed_loop_rate(self) -> float:
        return self.closed_loop_successes / self.n_boundaries


def run_medium_experiment(
    n_training_traces: int = 111,
    n_boundaries: int = 200,
    random_state: int = 0,
    settings: SimulatorSettings | None = None,
    confidence: float = 0.95,
) -> MediumExperimentResult:
    """The chapter-3 loop on the SIMULATOR: collect, train, then compare open and closed loop.

    Training traces come from open-loop rollouts on random boundaries, each labelled by
    whether the blade got stuck in the stiff medium (3.5.1); evaluation uses fresh boundaries,
    the same ones for both controllers.

    Returns
    -------
    MediumExperimentResult
    """
    if n_boundaries < 1 or n_training_traces < 20:
        raise MediumError("need at least 1 evaluation boundary and 20 training traces")
    rng = np.random.default_rng(random_state)
    simulator = TwoMediumSimulator(settings, random_state=random_state)
    training = simulator.cut(simulator.sample_boundaries(n_training_traces, rng), rng)
    classifier = MediumClassifier().fit(training.torques, training.stuck.astype(int))

    boundaries = simulator.sample_boundaries(n_boundaries, rng)
    open_loop = simulator.cut(boundaries, rng).success
    closed_loop = simulator.cut(boundaries, rng, classifier).success
    only_closed = int(np.sum(closed_loop & ~open_loop))
    only_open = int(np.sum(open_loop & ~closed_loop))
    discordant = only_closed + only_open
    p_value = float(binomtest(only_closed, discordant).pvalue) if discordant else 1.0
    logger.info(
        "medium experiment: open %d/%d, closed %d/%d",
        open_loop.sum(),
        n_boundaries,
        closed_loop.sum(),
        n_boundaries,
    )
    return MediumExperimentResult(
        n_boundaries=n_boundaries,
        open_loop_successes=int(open_loop.sum()),
        closed_loop_successes=int(closed_loop.sum()),
        open_loop_ci=_wilson(int(open_loop.sum()), n_boundaries, confidence),
        closed_loop_ci=_wilson(int(closed_loop.sum()), n_boundaries, confidence),
        only_closed_succeeded=only_closed,
        only_open_succeeded=only_open,
        paired_p_value=p_value,
        n_training_traces=n_training_traces,
        training_stuck_fraction=float(training.stuck.mean()),
        classifier_C=classifier.C_,
        validation_confusion=classifier.validation_confusion_,
    )
