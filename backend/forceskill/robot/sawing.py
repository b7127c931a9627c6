"""Sawing-parameter generator of human-like elliptical excision trajectories (thesis 6.2).

A blade trajectory is split into a smooth *nominal* part and a *behaviour* part
``z_b = z_m - z_n`` (6.1); x, y and pitch follow the nominal plus ``c * z_b`` (6.2). ``z_b`` is
encoded by Gaussian basis weights (6.3) whose sequence is an AR(2) process (6.4); a linear model
from the behaviour label (1 = pronounced sawing ... 10 = smooth) to the AR coefficients lets one
real number ``rho`` in [1, 10] generate new trajectories.

Notation and units: time ``t`` in seconds; positions ``x, y, z`` in millimetres (``z`` is height,
so a deeper cut is a lower ``z``); ``pitch`` in degrees. The thesis gives ``c_beta = -1.2`` without
units; here it is degrees of pitch per millimetre of ``z_b``.

The ten demonstrations of the thesis are not public. :func:`make_demonstrations` generates a
documented stand-in set along an elliptical contour; :func:`load_demonstrations_csv` reads real
recordings, and :class:`SawingModel` learns from either in the same way.
"""

from __future__ import annotations

import csv
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.signal import butter, filtfilt, lfilter, lfilter_zi
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

logger = logging.getLogger(__name__)

RHO_BOUNDS = (1.0, 10.0)
CSV_COLUMNS = ("demo", "t", "x", "y", "z", "pitch", "label")
_MIN_SAMPLES = 16
_SAMPLING_TOLERANCE = 1e-3


class TrajectoryError(ValueError):
    """A trajectory is malformed (shape, non-finite values, time axis) or too short."""


class RhoError(ValueError):
    """The sawing parameter rho lies outside [1, 10] or is not a finite number."""


@dataclass(frozen=True)
class PoseTrajectory:
    """A blade pose trajectory sampled uniformly in time.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time in seconds, strictly increasing with a constant step.
    x, y, z : ndarray, shape (n,)
        Blade tip position in millimetres (``z`` is height; cutting deeper lowers it).
    pitch : ndarray, shape (n,)
        Blade pitch (insertion angle) in degrees.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    pitch: np.ndarray

    def __post_init__(self) -> None:
        columns = {}
        for name in ("t", "x", "y", "z", "pitch"):
            value = np.array(getattr(self, name), dtype=float)  # a copy: frozen below
            if value.ndim != 1:
                raise TrajectoryError(f"trajectory column {name!r} must be 1-D, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise TrajectoryError(f"trajectory column {name!r} has NaN or infinite values")
            value.setflags(write=False)
            columns[name] = value
            object.__setattr__(self, name, value)
        lengths = {name: len(value) for name, value in columns.items()}
        if len(set(lengths.values())) != 1:
            raise TrajectoryError(f"trajectory columns differ in length: {lengths}")
        n = lengths["t"]
        if n < _MIN_SAMPLES:
            raise TrajectoryError(f"trajectory needs at least {_MIN_SAMPLES} samples, got {n}")
        steps = np.diff(columns["t"])
        if np.any(steps <= 0):
            raise TrajectoryError("trajectory time must be strictly increasing")
        if np.ptp(steps) > _SAMPLING_TOLERANCE * steps.mean():
            raise TrajectoryError("trajectory must be sampled at a constant time step")

    @property
    def sample_rate_hz(self) -> float:
        """Sampling rate in hertz."""
        return float((len(self.t) - 1) / (self.t[-1] - self.t[0]))

    @property
    def duration_s(self) -> float:
        """Duration in seconds."""
        return float(self.t[-1] - self.t[0])

    def as_array(self) -> np.ndarray:
        """Columns ``t, x, y, z, pitch`` as an array of shape (n, 5)."""
        return np.column_stack([self.t, self.x, self.y, self.z, self.pitch])


@dataclass(frozen=True)
class Demonstration:
    """A recorded (or synthesised) excision with its behaviour label (1 sawing ... 10 smooth)."""

    trajectory: PoseTrajectory
    label: float


@dataclass(frozen=True)
class CouplingCoefficients:
    """Scaling of ``z_b`` into x, y and pitch (6.2); thesis values by default.

    ``c_y`` changes sign on the second half of the y parabola (after its apex).
    """

    c_x: float = 0.2
    c_y: float = 0.13
    c_beta: float = -1.2


def check_rho(rho: float) -> float:
    """Return ``rho`` as a float, or raise :class:`RhoError` if it is outside [1, 10]."""
    value = float(rho)
    low, high = RHO_BOUNDS
    if not np.isfinite(value) or not low <= value <= high:
        raise RhoError(f"rho must be a number in [{low:g}, {high:g}], got {rho!r}")
    return value


def split_nominal(
    signal: np.ndarray, sample_rate_hz: float, cutoff_hz: float = 0.6, zero_phase: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Split a measured trace into nominal and behaviour components (6.1).

    The nominal part is a first-order Butterworth low-pass, the behaviour part the residual
    ``z_b = z_m - z_n``. The thesis filters once (``zero_phase=False``: causal, lagging the
    trace); the forceskill default filters forward and backward (``filtfilt``: no lag, but the
    response is that of a second-order filter), a documented departure.

    Parameters
    ----------
    signal : ndarray, shape (n,)
        Measured trace ``z_m``.
    sample_rate_hz : float
        Sampling rate; ``cutoff_hz`` must be below its Nyquist frequency.
    cutoff_hz : float
        Low-pass cutoff (the thesis uses 0.6 Hz).
    zero_phase : bool
        Forward-backward (True, forceskill) or a single forward pass (False, thesis).

    Returns
    -------
    nominal, behaviour : ndarray, shape (n,)
    """
    signal = np.asarray(signal, dtype=float)
    if not 0 < cutoff_hz < sample_rate_hz / 2:
        raise TrajectoryError(
            f"cutoff {cutoff_hz} Hz must lie between 0 and the Nyquist frequency "
            f"{sample_rate_hz / 2:g} Hz"
        )
    b, a = butter(1, cutoff_hz, fs=sample_rate_hz)
    if zero_phase:
        nominal = filtfilt(b, a, signal)
    else:
        nominal = lfilter(b, a, signal, zi=lfilter_zi(b, a) * signal[0])[0]
    return nominal, signal - nominal


def behaviour_power(
    trajectory: PoseTrajectory, cutoff_hz: float = 0.6, zero_phase: bool = True
) -> float:
    """Mean squared behaviour component ``z_b`` of a trajectory in mm^2 (low = smooth)."""
    _, behaviour = split_nominal(trajectory.z, trajectory.sample_rate_hz, cutoff_hz, zero_phase)
    return float(np.mean(behaviour**2))


def basis_matrix(t: np.ndarray, n_basis: int) -> np.ndarray:
    """Normalised Gaussian basis functions of (6.3) evaluated at ``t``.

    Centres ``c_i`` are evenly spaced over ``t``; widths ``h_i`` make neighbours cross at about
    60 % of their peak.

    Returns
    -------
    ndarray, shape (len(t), n_basis)
        ``psi_i(t) / sum_j psi_j(t)``.
    """
    t = np.asarray(t, dtype=float)
    centres = np.linspace(t[0], t[-1], n_basis)
    spacing = centres[1] - centres[0]
    width = 1.0 / spacing**2
    psi = np.exp(-width * (t[:, None] - centres[None, :]) ** 2)
    return psi / psi.sum(axis=1, keepdims=True)


def fit_ar2(weights: np.ndarray) -> tuple[float, float, float, float]:
    """Least-squares AR(2) fit ``theta_i = c + a1 theta_{i-1} + a2 theta_{i-2} + eps`` (6.4).

    Parameters
    ----------
    weights : ndarray, shape (N,)
        Basis weights ``theta``, N >= 5.

    Returns
    -------
    a1, a2, c, sigma : float
        AR coefficients, bias and the standard deviation of the innovations ``eps``.
    """
    theta = np.asarray(weights, dtype=float)
    if len(theta) < 5:
        raise TrajectoryError(f"AR(2) fit needs at least 5 weights, got {len(theta)}")
    design = np.column_stack([np.ones(len(theta) - 2), theta[1:-1], theta[:-2]])
    (c, a1, a2), *_ = np.linalg.lstsq(design, theta[2:], rcond=None)
    residual = theta[2:] - design @ np.array([c, a1, a2])
    sigma = float(np.sqrt(np.mean(residual**2)))
    return float(a1), float(a2), float(c), max(sigma, 1e-9)


def _stationary(a1: float, a2: float, margin: float = 0.02) -> tuple[float, float]:
    """Project AR(2) coefficients into the stationarity triangle (with a safety margin)."""
    a2_new = float(np.clip(a2, -1 + margin, 1 - margin))
    limit = 1 - margin - a2_new
    a1_new = float(np.clip(a1, -limit, limit))
    if (a1_new, a2_new) != (a1, a2):
        logger.warning(
            "AR(2) coefficients (%.3f, %.3f) are not stationary; using (%.3f, %.3f)",
            a1,
            a2,
            a1_new,
            a2_new,
        )
    return a1_new, a2_new


def _apex_index(y: np.ndarray) -> int:
    """Index of the apex of the y parabola (largest distance from its end-to-end chord)."""
    chord = np.linspace(y[0], y[-1], len(y))
    return int(np.argmax(np.abs(y - chord)))


def apply_behaviour(
    nominal: PoseTrajectory,
    behaviour: np.ndarray,
    coefficients: CouplingCoefficients | None = None,
) -> PoseTrajectory:
    """Add a behaviour component to a nominal trajectory by (6.1) and (6.2).

    Parameters
    ----------
    nominal : PoseTrajectory
        Nominal (smooth) trajectory, n samples.
    behaviour : ndarray, shape (n,)
        ``z_b`` in millimetres.
    coefficients : CouplingCoefficients, optional
        ``c_x, c_y, c_beta``; ``c_y`` is negated after the apex of the y parabola.
    """
    coefficients = coefficients or CouplingCoefficients()
    behaviour = np.asarray(behaviour, dtype=float)
    if behaviour.shape != nominal.t.shape:
        raise TrajectoryError(
            f"behaviour has shape {behaviour.shape}, the nominal trajectory {nominal.t.shape}"
        )
    sign_y = np.where(np.arange(len(behaviour)) <= _apex_index(nominal.y), 1.0, -1.0)
    return PoseTrajectory(
        t=nominal.t,
        x=nominal.x + coefficients.c_x * behaviour,
        y=nominal.y + coefficients.c_y * sign_y * behaviour,
        z=nominal.z + behaviour,
        pitch=nominal.pitch + coefficients.c_beta * behaviour,
    )


@dataclass(frozen=True)
class BehaviourCode:
    """The AR(2) description of one demonstration's basis weights (6.4)."""

    label: float
    a1: float
    a2: float
    c: float
    sigma: float


class SawingModel(BaseEstimator):
    """Learn the label -> AR(2) mapping from demonstrations and generate trajectories (6.1-6.4).

    Follows the scikit-learn contract: hyperparameters stored untouched, validated in
    :meth:`fit`, fitted state in trailing-underscore attributes. :meth:`thesis` builds the
    model with the thesis' choices; the defaults are forceskill's, which depart from it in two
    documented ways (``zero_phase`` and ``regress_scale``).

    Parameters
    ----------
    cutoff_hz : float
        Nominal low-pass cutoff (thesis: 0.6 Hz).
    basis_per_second : float
        Density of Gaussian basis functions; the count scales with duration so the AR(2)
        dynamics of the weights keep their meaning in time for any trajectory length.
    coefficients : CouplingCoefficients, optional
        Coupling of ``z_b`` into x, y and pitch (thesis: 0.2, 0.13, -1.2).
    zero_phase : bool
        Nominal by forward-backward filtering (True, forceskill: no lag, effectively a
        second-order response) or by one pass of the first-order filter (False, thesis).
    regress_scale : bool
        Regress ``(a1, a2, c, log sigma)`` on the label (True, forceskill: the amplitude of
        ``z_b`` follows the label directly) or only ``(a1, a2)`` as the thesis does (False: the
        bias and innovation scale are the demonstrations' means, ``c`` averaged and ``sigma``
        the geometric mean, so the amplitude follows the label only through the AR dynamics).

    Attributes
    ----------
    codes_ : list of BehaviourCode
        Per-demonstration AR(2) fit.
    label_model_ : ndarray, shape (2, 4)
        Intercept (row 0) and slope (row 1) of the linear map from label to
        ``(a1, a2, c, log sigma)`` (slopes of ``c`` and ``log sigma`` are 0 when
        ``regress_scale`` is False; the bias holds the mean residual the low-pass leaves at
        insertion and withdrawal).
    """

    def __init__(
        self,
        cutoff_hz: float = 0.6,
        basis_per_second: float = 8.0,
        coefficients: CouplingCoefficients | None = None,
        zero_phase: bool = True,
        regress_scale: bool = True,
    ) -> None:
        self.cutoff_hz = cutoff_hz
        self.basis_per_second = basis_per_second
        self.coefficients = coefficients
        self.zero_phase = zero_phase
        self.regress_scale = regress_scale

    @classmethod
    def thesis(cls, **overrides: object) -> SawingModel:
        """The thesis' generator: single-pass 0.6 Hz filter, label -> (a1, a2) only (6.2)."""
        return cls(**({"zero_phase": False, "regress_scale": False} | overrides))

    def _n_basis(self, duration_s: float) -> int:
        return max(5, round(duration_s * self.basis_per_second))

    def encode(self, trajectory: PoseTrajectory) -> np.ndarray:
        """Basis weights ``theta`` of a trajectory's behaviour component (6.3), shape (N,)."""
        _, behaviour = split_nominal(
            trajectory.z, trajectory.sample_rate_hz, self.cutoff_hz, self.zero_phase
        )
        phi = basis_matrix(trajectory.t, self._n_basis(trajectory.duration_s))
        weights, *_ = np.linalg.lstsq(phi, behaviour, rcond=None)
        return weights

    def fit(self, demonstrations: Sequence[Demonstration]) -> SawingModel:
        """Fit AR(2) codes per demonstration and the linear label model; returns self."""
        if self.basis_per_second <= 0:
            raise ValueError(f"basis_per_second must be positive, got {self.basis_per_second}")
        if len(demonstrations) < 2:
            raise ValueError(f"need at least 2 demonstrations, got {len(demonstrations)}")
        labels = np.array([float(d.label) for d in demonstrations])
        if np.unique(labels).size < 2:
            raise ValueError("demonstrations need at least two different behaviour labels")
        low, high = RHO_BOUNDS
        if not np.all((labels >= low) & (labels <= high)):
            raise ValueError(f"behaviour labels must lie in [{low:g}, {high:g}], got {labels}")
        codes = []
        for demo in demonstrations:
            a1, a2, c, sigma = fit_ar2(self.encode(demo.trajectory))
            codes.append(BehaviourCode(float(demo.label), a1, a2, c, sigma))
        targets = np.array([[k.a1, k.a2, k.c, np.log(k.sigma)] for k in codes])
        design = np.column_stack([np.ones_like(labels), labels])
        self.label_model_, *_ = np.linalg.lstsq(design, targets, rcond=None)
        if not self.regress_scale:
            self.label_model_[:, 2:] = [targets[:, 2:].mean(axis=0), [0.0, 0.0]]
        self.codes_ = codes
        return self

    def behaviour_parameters(self, rho: float) -> BehaviourCode:
        """AR(2) parameters predicted for ``rho`` by the linear label model (stationary)."""
        check_is_fitted(self, "label_model_")
        rho = check_rho(rho)
        a1, a2, c, log_sigma = np.array([1.0, rho]) @ self.label_model_
        a1, a2 = _stationary(float(a1), float(a2))
        return BehaviourCode(rho, a1, a2, float(c), float(np.exp(log_sigma)))

    def sample_behaviour(
        self, rho: float, t: np.ndarray, random_state: int | np.random.Generator | None = None
    ) -> np.ndarray:
        """Sample ``z_b`` on time axis ``t`` (shape (n,)) for sawing parameter ``rho``."""
        params = self.behaviour_parameters(rho)
        rng = np.random.default_rng(random_state)
        t = np.asarray(t, dtype=float)
        n_basis = self._n_basis(t[-1] - t[0])
        burn_in = 50
        innovations = params.sigma * rng.standard_normal(n_basis + burn_in)
        mean = params.c / max(1.0 - params.a1 - params.a2, 1e-6)
        theta = lfilter([1.0], [1.0, -params.a1, -params.a2], innovations)
        return basis_matrix(t, n_basis) @ (theta[burn_in:] + mean)

    def generate(
        self,
        rho: float,
        nominal: PoseTrajectory,
        random_state: int | np.random.Generator | None = None,
    ) -> PoseTrajectory:
        """Generate a human-like pose trajectory with sawing amount ``rho`` (6.1-6.4).

        Parameters
        ----------
        rho : float
            Sawing parameter in [1, 10]: 1 pronounced sawing, 10 smooth.
        nominal : PoseTrajectory
            The smooth cutting trajectory to modulate.
        random_state : int or Generator, optional
            Seed of the AR(2) innovations; the same seed gives the same trajectory.
        """
        if not isinstance(nominal, PoseTrajectory):
            raise TrajectoryError(f"nominal must be a PoseTrajectory, got {type(nominal).__name__}")
        behaviour = self.sample_behaviour(rho, nominal.t, random_state)
        return apply_behaviour(nominal, behaviour, self.coefficients)


def elliptical_arc(
    arc: str = "upper",
    major_mm: float = 40.0,
    minor_mm: float = 15.0,
    depth_mm: float = 4.0,
    pitch_deg: float = 45.0,
    duration_s: float = 5.0,
    sample_rate_hz: float = 30.0,
    insertion_s: float = 1.0,
) -> PoseTrajectory:
    """Nominal blade trajectory along one arc of an elliptical excision contour.

    The tip runs at constant angular rate from ``x = -major/2`` to ``x = +major/2`` along the
    upper (``y >= 0``) or lower (``y <= 0``) half of the ellipse; it sinks to ``depth_mm`` below
    the surface (``z = 0``) over ``insertion_s`` and rises again over the same time at the end.

    Returns
    -------
    PoseTrajectory
        ``round(duration_s * sample_rate_hz) + 1`` samples.
    """
    if arc not in ("upper", "lower"):
        raise ValueError(f"arc must be 'upper' or 'lower', got {arc!r}")
    if min(major_mm, minor_mm, depth_mm, duration_s, sample_rate_hz) <= 0:
        raise ValueError("ellipse axes, depth, duration and sample rate must be positive")
    if not 0 < insertion_s < duration_s / 2:
        raise ValueError("insertion_s must be positive and shorter than half the duration")
    n = round(duration_s * sample_rate_hz) + 1
    t = np.linspace(0.0, duration_s, n)
    angle = np.pi * (1.0 - t / duration_s)
    sign = 1.0 if arc == "upper" else -1.0
    ramp = np.clip(np.minimum(t, duration_s - t) / insertion_s, 0.0, 1.0)
    sink = 0.5 - 0.5 * np.cos(np.pi * ramp)
    return PoseTrajectory(
        t=t,
        x=0.5 * major_mm * np.cos(angle),
        y=sign * 0.5 * minor_mm * np.sin(angle),
        z=-depth_mm * sink,
        pitch=np.full(n, pitch_deg),
    )


def synthetic_sawing(
    label: float,
    t: np.ndarray,
    random_state: int | np.random.Generator | None = None,
    frequency_hz: float = 1.5,
    max_rms_mm: float = 1.5,
    min_rms_mm: float = 0.1,
) -> np.ndarray:
    """A stand-in sawing component ``z_b`` for a demonstration with behaviour ``label``.

    Narrow-band noise around ``frequency_hz`` (a second-order resonator on white noise). With
    ``s = (10 - label) / 9`` the pole radius is ``0.85 + 0.13 s`` (sharper oscillation when
    sawing) and the RMS amplitude ``min_rms + s (max_rms - min_rms)`` millimetres.

    Returns
    -------
    ndarray, shape (len(t),)
    """
    strength = (10.0 - check_rho(label)) / 9.0
    t = np.asarray(t, dtype=float)
    dt = t[1] - t[0]
    radius = 0.85 + 0.13 * strength
    omega = 2 * np.pi * frequency_hz * dt
    rng = np.random.default_rng(random_state)
    burn_in = 200
    noise = rng.standard_normal(len(t) + burn_in)
    trace = lfilter([1.0], [1.0, -2 * radius * np.cos(omega), radius**2], noise)[burn_in:]
    trace -= trace.mean()
    rms = min_rms_mm + strength * (max_rms_mm - min_rms_mm)
    return trace * rms / np.sqrt(np.mean(trace**2))


def make_demonstrations(
    labels: Sequence[float] = tuple(range(1, 11)),
    arc: str = "upper",
    random_state: int | None = 0,
    measurement_noise_mm: float = 0.02,
    coefficients: CouplingCoefficients | None = None,
) -> list[Demonstration]:
    """Generate a stand-in demonstration set, one excision arc per behaviour label.

    Each demonstration is :func:`elliptical_arc` plus :func:`synthetic_sawing` coupled into x, y
    and pitch by (6.2), plus independent Gaussian measurement noise on every channel (pitch noise
    in degrees equals the position noise in millimetres). Seeded: the same ``random_state``
    gives the same set. These are synthetic, not the thesis' recordings.
    """
    rng = np.random.default_rng(random_state)
    nominal = elliptical_arc(arc)
    demonstrations = []
    for label in labels:
        behaviour = synthetic_sawing(label, nominal.t, rng)
        clean = apply_behaviour(nominal, behaviour, coefficients)
        noise = measurement_noise_mm * rng.standard_normal((4, len(clean.t)))
        noisy = PoseTrajectory(
            t=clean.t,
            x=clean.x + noise[0],
            y=clean.y + noise[1],
            z=clean.z + noise[2],
            pitch=clean.pitch + noise[3],
        )
        demonstrations.append(Demonstration(noisy, float(label)))
    return demonstrations


def load_demonstrations_csv(path: str | Path) -> list[Demonstration]:
    """Read recorded demonstrations from a CSV file.

    Columns (header required, extra columns ignored): ``demo`` (any identifier), ``t`` (s),
    ``x, y, z`` (mm), ``pitch`` (degrees), ``label`` (1 sawing ... 10 smooth, constant within a
    demo). Rows of one demo may be in any order; they are sorted by ``t``.
    """
    path = Path(path)
    with path.open(newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        missing = set(CSV_COLUMNS) - set(reader.fieldnames or ())
        if missing:
            raise TrajectoryError(f"{path}: missing CSV columns {sorted(missing)}")
        rows: dict[str, list[dict[str, str]]] = {}
        for row in reader:
            rows.setdefault(row["demo"], []).append(row)
    if not rows:
        raise TrajectoryError(f"{path}: no demonstration rows")
    demonstrations = []
    for demo, demo_rows in rows.items():
        try:
            values = np.array([[float(r[c]) for c in CSV_COLUMNS[1:]] for r in demo_rows])
        except ValueError as error:
            raise TrajectoryError(f"{path}: demo {demo!r} has a non-numeric value") from error
        values = values[np.argsort(values[:, 0])]
        labels = np.unique(values[:, -1])
        if labels.size != 1:
            raise TrajectoryError(f"{path}: demo {demo!r} has more than one label")
        t, x, y, z, pitch = values[:, :-1].T
        try:
            trajectory = PoseTrajectory(t=t, x=x, y=y, z=z, pitch=pitch)
        except TrajectoryError as error:
            raise TrajectoryError(f"{path}: demo {demo!r}: {error}") from error
        demonstrations.append(Demonstration(trajectory, float(labels[0])))
    return demonstrations
