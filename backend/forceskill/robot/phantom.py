"""SIMULATED tissue phantom: blade pose trajectory in, excision force profile out.

This is a simulator, not a measurement. It exists so that the sawing-parameter optimisation loop
(thesis 6.3) runs without a robot, in tests and in the simulated study mode. Every result it
returns carries ``simulated = True`` and the :data:`SIMULATED_LABEL` text.

Model, per sample at 30 Hz:

* the blade's push speed ``v_p`` is its planar tip speed and its slice speed ``v_s`` the sliding
  of the edge produced by vertical and pitch motion; their ratio ``xi = v_s / v_p`` is the
  slice/push ratio of thesis 2.2.3;
* the engaged share of the edge grows with depth as ``(depth / reference depth) ** gamma``
  (force is proportional to contact length, 2.5; ``gamma = 1`` a straight edge, ``0.5`` a round
  belly whose chord grows as the square root of the depth);
* the blade's vertical speed loads the edge: sinking presses it into the tissue, rising unloads
  it (the drive is ``v_p - g dz/dt``, never below zero), so each sawing stroke alternates high
  and low force;
* slicing lowers the resistance to cutting by ``1 / sqrt(1 + (k xi)^2)`` (the Atkins slice/push
  effect), so the effective cutting velocity is ``v = G e drive / sqrt(1 + (k xi)^2)`` with ``e``
  the engaged share and ``G`` the tissue's resistance relative to the damper;
* the force follows the Maxwell body ``(eta/E) f' + f = eta v`` (5.1, 6.5), integrated exactly
  for piecewise-constant ``v``;
* random tissue re-tensioning events by the (simulated) assistant's hand briefly relax the force
  (trial-to-trial variation that does not depend on the trajectory);
* additive Gaussian sensor noise;
* a trial's profiles are windows opened at each excision's force onset, by the segmenter's
  rule for recorded incisions (:func:`onset_start`), not at the start of the trajectory.

The free parameters (G, k, g, gamma and the re-tensioning rate) are fitted to the thesis'
published chapter 6 numbers by ``scripts/fit_phantom.py`` (the FITTED block below). Randomness
is drawn up front from one seeded generator, so the same seed gives the same uniform draws for
every trajectory (common random numbers: differences between trajectories are not re-sampled
noise).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.signal import lfilter
from scipy.special import ndtri

from forceskill.robot.sawing import PoseTrajectory, TrajectoryError

SIMULATED_LABEL = "SIMULATED phantom (forceskill.robot.phantom), not a measurement"
SAMPLE_RATE_HZ = 30.0
MIN_SAMPLES = 120
ONSET_SHARE = 0.5 / 4.0
"""Onset threshold as a share of the peak: the segmenter's 0.5 N on the reference's 4 N scale."""
FOOT_SHARE = 0.15 / 4.0
"""Foot of the rise as a share of the peak: the segmenter's 0.15 N rest threshold, same scale."""
LEAD_SAMPLES = 6
"""Samples of lead-in before the foot: the segmenter's 0.2 s at 30 Hz."""

# Fitted to the thesis' published chapter 6 numbers (Pearson r of rho against each feature,
# Fig. 6.4/6.6, and the experts' optima, Fig. 6.5) by scripts/fit_phantom.py; rerun
# `python3 scripts/fit_phantom.py --write` to refit. Do not edit by hand.
# BEGIN FITTED
FITTED: dict[str, float] = {
    "cutting_gain": 1.524,
    "slice_gain": 0.9482,
    "indentation_gain": 2.351,
    "retension_rate_hz": 0.4207,
    "depth_exponent": 0.7291,
}
# END FITTED


@dataclass(frozen=True)
class PhantomParameters:
    """Material, contact and event parameters of the simulated phantom.

    The defaults are :data:`FITTED` where a parameter is fitted (see there), the thesis'
    Maxwell constants and fixed event shapes otherwise.

    Attributes
    ----------
    stiffness_n_per_cm, damping_n_s_per_cm : float
        Maxwell spring ``E`` and damper ``eta`` (thesis 5.1: 1 N/cm and 0.5 N s/cm).
    cutting_gain : float
        Tissue resistance relative to the damper: the effective cutting velocity is this times
        the engaged, slice-reduced push speed (sets the force level; fitted).
    reference_depth_mm : float
        Insertion depth at which the whole cutting edge would be engaged: twice the nominal
        4 mm, so sawing excursions of the depth never engage the whole edge.
    depth_exponent : float
        ``gamma`` in the engaged share ``(depth / reference_depth) ** gamma``: 1 for a straight
        edge, 0.5 for a round belly; how strongly depth excursions modulate the force (fitted).
    slice_gain : float
        ``k`` in the slice/push resistance factor ``1 / sqrt(1 + (k xi)^2)`` (fitted).
    indentation_gain : float
        Share of the blade's vertical speed that loads the edge: sinking presses it into the
        tissue (adds to the drive), rising unloads it (subtracts, never below zero), so each
        sawing stroke alternates high and low force (fitted).
    edge_lever_cm : float
        Distance from the pivot to the cutting edge; pitch rate times this is edge sliding.
    retension_rate_hz : float
        Rate of random tissue re-tensioning events (Poisson; fitted): trial-to-trial variation
        that does not depend on the blade trajectory.
    retension_drop : tuple of float
        Range of the fraction of force lost at a re-tensioning event (uniform).
    retension_recovery_s : float
        Time constant of the tension recovering after an event.
    event_duration_s : float
        Time over which a re-tensioning releases its share of the force.
    noise_n : float
        Standard deviation of the additive sensor noise, newtons.
    """

    stiffness_n_per_cm: float = 1.0
    damping_n_s_per_cm: float = 0.5
    cutting_gain: float = FITTED["cutting_gain"]
    reference_depth_mm: float = 8.0
    depth_exponent: float = FITTED["depth_exponent"]
    slice_gain: float = FITTED["slice_gain"]
    indentation_gain: float = FITTED["indentation_gain"]
    edge_lever_cm: float = 1.0
    retension_rate_hz: float = FITTED["retension_rate_hz"]
    retension_drop: tuple[float, float] = (0.2, 0.5)
    retension_recovery_s: float = 0.4
    event_duration_s: float = 0.15
    noise_n: float = 0.005

    def __post_init__(self) -> None:
        positive = {
            "stiffness_n_per_cm": self.stiffness_n_per_cm,
            "damping_n_s_per_cm": self.damping_n_s_per_cm,
            "cutting_gain": self.cutting_gain,
            "reference_depth_mm": self.reference_depth_mm,
            "retension_recovery_s": self.retension_recovery_s,
            "event_duration_s": self.event_duration_s,
            "depth_exponent": self.depth_exponent,
        }
        for name, value in positive.items():
            if not value > 0:
                raise ValueError(f"phantom parameter {name} must be positive, got {value}")
        non_negative = {
            "slice_gain": self.slice_gain,
            "indentation_gain": self.indentation_gain,
            "edge_lever_cm": self.edge_lever_cm,
            "retension_rate_hz": self.retension_rate_hz,
            "noise_n": self.noise_n,
        }
        for name, value in non_negative.items():
            if not value >= 0:
                raise ValueError(f"phantom parameter {name} must be non-negative, got {value}")
        low, high = self.retension_drop
        if not 0 <= low <= high < 1:
            raise ValueError("retension_drop must be fractions in [0, 1)")

    def to_dict(self) -> dict[str, float | list[float]]:
        """JSON-safe representation (the tuple as a list)."""
        data: dict[str, float | list[float]] = dict(asdict(self))
        data["retension_drop"] = list(self.retension_drop)
        return data


@dataclass(frozen=True)
class PhantomExcision:
    """One SIMULATED excision force profile and the quantities that produced it.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time in seconds at 30 Hz, n >= 120.
    force : ndarray, shape (n,)
        Simulated excision force in newtons (including sensor noise).
    cutting_velocity : ndarray, shape (n,)
        Effective cutting velocity driving the Maxwell body, cm/s.
    slice_push_ratio : ndarray, shape (n,)
        ``xi = v_s / v_p`` per sample.
    retension_times : ndarray, shape (k,)
        Times (s) of re-tensioning events.
    """

    t: np.ndarray
    force: np.ndarray
    cutting_velocity: np.ndarray
    slice_push_ratio: np.ndarray
    retension_times: np.ndarray
    simulated: bool = field(default=True, init=False)
    label: str = field(default=SIMULATED_LABEL, init=False)


def _resample(trajectory: PoseTrajectory) -> tuple[np.ndarray, np.ndarray]:
    """Trajectory on the 30 Hz grid: time (n,) and columns x, y, z, pitch (4, n)."""
    n = int(np.floor(trajectory.duration_s * SAMPLE_RATE_HZ + 1e-9)) + 1
    if n < MIN_SAMPLES:
        raise TrajectoryError(
            f"a phantom excision needs at least {MIN_SAMPLES / SAMPLE_RATE_HZ:g} s of trajectory "
            f"({MIN_SAMPLES} samples at {SAMPLE_RATE_HZ:g} Hz), got {trajectory.duration_s:.2f} s"
        )
    t = trajectory.t[0] + np.arange(n) / SAMPLE_RATE_HZ
    columns = np.array(
        [np.interp(t, trajectory.t, getattr(trajectory, c)) for c in ("x", "y", "z", "pitch")]
    )
    return t - t[0], columns


def simulate_excision(
    trajectory: PoseTrajectory,
    random_state: int | np.random.Generator | None = None,
    parameters: PhantomParameters | None = None,
) -> PhantomExcision:
    """SIMULATED excision force of one blade trajectory through the phantom.

    Parameters
    ----------
    trajectory : PoseTrajectory
        Blade pose (mm, degrees), at least 4 s long (120 samples at 30 Hz); resampled to 30 Hz.
        The phantom surface is ``z = 0``; the edge is engaged where ``z < 0``.
    random_state : int or Generator, optional
        Seed of events and noise; the same seed and trajectory give the same profile.
    parameters : PhantomParameters, optional
        Defaults to the thesis' Maxwell constants and the documented event model.

    Returns
    -------
    PhantomExcision
        Force in newtons at 30 Hz (``simulated`` is True).
    """
    if not isinstance(trajectory, PoseTrajectory):
        raise TrajectoryError(
            f"trajectory must be a PoseTrajectory, got {type(trajectory).__name__}"
        )
    p = parameters or PhantomParameters()
    t, (x, y, z, pitch) = _resample(trajectory)
    n = len(t)
    dt = 1.0 / SAMPLE_RATE_HZ
    rng = np.random.default_rng(random_state)
    retension_draw, retension_size, noise = rng.random((3, n))

    mm_to_cm = 0.1
    push = np.hypot(np.gradient(x, dt), np.gradient(y, dt)) * mm_to_cm
    slide = np.abs(np.gradient(z, dt)) * mm_to_cm
    slide += p.edge_lever_cm * np.abs(np.gradient(np.deg2rad(pitch), dt))
    ratio = slide / np.maximum(push, 1e-3)
    engaged = np.clip(-z / p.reference_depth_mm, 0.0, 1.0) ** p.depth_exponent
    drive = np.maximum(push - p.indentation_gain * np.gradient(z, dt) * mm_to_cm, 0.0)
    velocity = p.cutting_gain * engaged * drive / np.sqrt(1.0 + (p.slice_gain * ratio) ** 2)

    retensions = (retension_draw < p.retension_rate_hz * dt) & (engaged > 0)
    low, high = p.retension_drop
    drops = low + (high - low) * retension_size

    decay = np.exp(-dt * p.stiffness_n_per_cm / p.damping_n_s_per_cm)
    level = lfilter([0.0, (1.0 - decay) * p.damping_n_s_per_cm], [1.0, -decay], velocity, zi=[0.0])[
        0
    ]
    recovery = np.exp(-dt / p.retension_recovery_s)
    steps = max(1, round(p.event_duration_s * SAMPLE_RATE_HZ))
    tension = np.ones(n)
    current, left, step = 1.0, 0, 1.0
    for i in range(1, n):
        current = 1.0 - recovery * (1.0 - current)
        if retensions[i]:
            left, step = steps, (1.0 - drops[i]) ** (1.0 / steps)
        if left:
            current *= step
            left -= 1
        tension[i] = current
    sensor_noise = p.noise_n * ndtri(np.clip(noise, 1e-12, 1 - 1e-12))
    return PhantomExcision(
        t=t,
        force=tension * level + sensor_noise,
        cutting_velocity=velocity,
        slice_push_ratio=ratio,
        retension_times=t[retensions],
    )


def onset_start(force: np.ndarray, n_samples: int = MIN_SAMPLES) -> int:
    """First sample of an excision's window, aligned at onset like a recorded profile.

    The rule of the live segmenter (``analysis/segmentation.py``) in shares of the excision's
    peak, as the reference profiles are scaled to a 4 N peak: the onset is the first sample
    above :data:`ONSET_SHARE` of the peak, the window opens :data:`LEAD_SAMPLES` before the
    foot of that rise (the first sample of the run above :data:`FOOT_SHARE` that contains the
    onset), and never so late that fewer than ``n_samples`` remain.
    """
    peak = float(np.max(force))
    if not peak > 0:
        return 0
    onset = int(np.argmax(force > ONSET_SHARE * peak))
    below = np.flatnonzero(force[: onset + 1] <= FOOT_SHARE * peak)
    foot = int(below[-1]) + 1 if below.size else 0
    return int(np.clip(foot - LEAD_SAMPLES, 0, len(force) - n_samples))


def simulate_trial(
    trajectories: Sequence[PoseTrajectory],
    random_state: int | None = None,
    parameters: PhantomParameters | None = None,
    n_samples: int = MIN_SAMPLES,
) -> np.ndarray:
    """SIMULATED force profiles of a trial (one profile per incision), onset-aligned windows.

    Each excision's window of ``n_samples`` opens where :func:`onset_start` puts it, as the
    segmenter aligns a recorded incision, so the slow sinking of the blade before the force
    rises is not part of the profile. Incision ``i`` uses the seed sequence child ``i`` of
    ``random_state``, so a trial is reproducible and incisions are independent.

    Returns
    -------
    ndarray, shape (len(trajectories), n_samples)
        Force in newtons at 30 Hz.
    """
    if not trajectories:
        raise TrajectoryError("a trial needs at least one trajectory")
    if n_samples < 1:
        raise ValueError(f"n_samples must be positive, got {n_samples}")
    seeds = np.random.SeedSequence(random_state).spawn(len(trajectories))
    profiles = []
    for trajectory, seed in zip(trajectories, seeds, strict=True):
        force = simulate_excision(trajectory, np.random.default_rng(seed), parameters).force
        if len(force) < n_samples:
            raise TrajectoryError(
                f"trajectory gives {len(force)} samples, fewer than the window of {n_samples}"
            )
        start = onset_start(force, n_samples)
        profiles.append(force[start : start + n_samples])
    return np.array(profiles)
