"""Demonstration processing for learning cutting skills (4.4.2, 4.20, 4.21).

A tracker records the pose of a sensor on the tool. The pipeline of the thesis turns it into
blade demonstrations: sensor-to-blade transform ``T_wb = T_ws T_sb`` (4.20), segment selection,
subtraction of the initial position, and a zero-phase 3rd-order Butterworth low-pass whose
cut-off is 1/25 of the sampling rate. Irregularly sampled input is first resampled to its
median rate (linear for positions, slerp for orientations), because the filter needs uniform
samples. Positions are in metres, times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, filtfilt
from scipy.spatial.transform import Rotation, Slerp

from forceskill.robot import so3
from forceskill.robot.nonholonomic import constraint_residual

MIN_SAMPLES = 16
"""Fewest samples a demonstration may have (the zero-phase filter pads 12 on each side)."""

QUATERNION_NORM_TOLERANCE = 1e-3
ROTATION_TOLERANCE = 1e-6
UNIFORM_RATE_TOLERANCE = 0.01
"""Relative spread of sampling intervals above which a trajectory is resampled."""


class DemonstrationError(ValueError):
    """A demonstration cannot be used as given; the message says what to fix."""


@dataclass(frozen=True)
class PoseTrajectory:
    """A timed pose trajectory, validated on construction.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Strictly increasing times, seconds.
    positions : ndarray, shape (n, 3)
        Metres.
    rotations : ndarray, shape (n, 3, 3)
        Orientation of the tracked frame in the world frame.
    """

    t: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        positions = np.asarray(self.positions, dtype=float)
        rotations = np.asarray(self.rotations, dtype=float)
        if (
            t.ndim != 1
            or positions.shape != (t.shape[0], 3)
            or rotations.shape
            != (
                t.shape[0],
                3,
                3,
            )
        ):
            raise DemonstrationError(
                "expected t (n,), positions (n, 3), rotations (n, 3, 3); got "
                f"{t.shape}, {positions.shape}, {rotations.shape}"
            )
        if t.shape[0] < MIN_SAMPLES:
            raise DemonstrationError(
                f"a demonstration needs at least {MIN_SAMPLES} samples, got {t.shape[0]}"
            )
        for name, values in (("t", t), ("positions", positions), ("orientations", rotations)):
            bad = np.flatnonzero(~np.all(np.isfinite(values.reshape(t.shape[0], -1)), axis=1))
            if bad.size:
                raise DemonstrationError(
                    f"{name} contain NaN or infinite values (first at sample {bad[0]})"
                )
        steps = np.diff(t)
        if np.any(steps <= 0.0):
            first = int(np.flatnonzero(steps <= 0.0)[0])
            raise DemonstrationError(
                f"time must be strictly increasing; sample {first + 1} (t={t[first + 1]}) "
                f"does not come after sample {first} (t={t[first]})"
            )
        orthogonality = np.abs(rotations @ np.swapaxes(rotations, -1, -2) - np.eye(3)).max(
            axis=(1, 2)
        )
        if np.any(orthogonality > ROTATION_TOLERANCE) or np.any(np.linalg.det(rotations) <= 0):
            raise DemonstrationError("orientations must be proper rotation matrices")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "rotations", rotations)

    @classmethod
    def from_quaternions(
        cls, t: np.ndarray, positions: np.ndarray, quaternions_xyzw: np.ndarray
    ) -> PoseTrajectory:
        """Build from scalar-last quaternions, refusing those that are not unit length.

        Parameters
        ----------
        t : ndarray, shape (n,)
        positions : ndarray, shape (n, 3)
        quaternions_xyzw : ndarray, shape (n, 4)
        """
        quaternions = np.asarray(quaternions_xyzw, dtype=float)
        if quaternions.ndim != 2 or quaternions.shape[1] != 4:
            raise DemonstrationError(f"expected quaternions (n, 4), got {quaternions.shape}")
        if not np.all(np.isfinite(quaternions)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(quaternions), axis=1))[0])
            raise DemonstrationError(f"quaternions contain NaN or infinite values (sample {bad})")
        norms = np.linalg.norm(quaternions, axis=1)
        off = np.flatnonzero(np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE)
        if off.size:
            raise DemonstrationError(
                f"quaternions must have unit norm (within {QUATERNION_NORM_TOLERANCE}); sample "
                f"{off[0]} has norm {norms[off[0]]:.6g}. Columns must be qx, qy, qz, qw."
            )
        return cls(t, positions, so3.quaternions_to_matrices(quaternions / norms[:, None]))

    @property
    def quaternions(self) -> np.ndarray:
        """Scalar-last unit quaternions, shape (n, 4)."""
        return so3.matrices_to_quaternions(self.rotations)

    @property
    def sampling_rate(self) -> float:
        """Median sampling rate in Hz."""
        return float(1.0 / np.median(np.diff(self.t)))


@dataclass(frozen=True)
class BladeTransform:
    """Pose ``T_sb`` of the blade frame in the sensor frame (4.20).

    The default is the tool of the thesis: no rotation, the blade frame 5.2 cm along ``x_s``
    and 1.3 cm along ``z_s`` from the sensor (given in metres here).

    Attributes
    ----------
    rotation : ndarray, shape (3, 3)
        ``R_sb``.
    translation : ndarray, shape (3,)
        ``t_sb`` in metres.
    """

    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.array([0.052, 0.0, 0.013]))


def sensor_to_blade(trajectory: PoseTrajectory, transform: BladeTransform) -> PoseTrajectory:
    """Blade poses ``T_wb(t) = T_ws(t) T_sb`` (4.20)."""
    rotations = trajectory.rotations @ transform.rotation
    positions = trajectory.positions + trajectory.rotations @ transform.translation
    return PoseTrajectory(trajectory.t, positions, rotations)


def select_segment(trajectory: PoseTrajectory, t_start: float, t_end: float) -> PoseTrajectory:
    """The samples with ``t_start <= t <= t_end``, time restarted at zero."""
    keep = (trajectory.t >= t_start) & (trajectory.t <= t_end)
    if np.count_nonzero(keep) < MIN_SAMPLES:
        raise DemonstrationError(
            f"segment [{t_start}, {t_end}] s holds {np.count_nonzero(keep)} samples; "
            f"at least {MIN_SAMPLES} are needed"
        )
    t = trajectory.t[keep]
    return PoseTrajectory(t - t[0], trajectory.positions[keep], trajectory.rotations[keep])


def subtract_origin(trajectory: PoseTrajectory) -> PoseTrajectory:
    """Positions relative to the first one, so the demonstration starts at the origin."""
    return PoseTrajectory(
        trajectory.t, trajectory.positions - trajectory.positions[0], trajectory.rotations
    )


def resample_uniform(trajectory: PoseTrajectory, rate: float | None = None) -> PoseTrajectory:
    """Resample to a uniform rate (default: the median rate); positions linear, slerp otherwise."""
    rate = trajectory.sampling_rate if rate is None else float(rate)
    t = trajectory.t
    n = int(np.floor((t[-1] - t[0]) * rate + 1e-9)) + 1
    grid = t[0] + np.arange(n) / rate
    positions = np.stack([np.interp(grid, t, trajectory.positions[:, i]) for i in range(3)], axis=1)
    rotations = Slerp(t, Rotation.from_matrix(trajectory.rotations))(grid).as_matrix()
    return PoseTrajectory(grid, positions, rotations)


def is_uniformly_sampled(t: np.ndarray) -> bool:
    """Whether all sampling intervals are within 1 % of their median."""
    steps = np.diff(t)
    return bool(
        np.all(np.abs(steps - np.median(steps)) <= UNIFORM_RATE_TOLERANCE * np.median(steps))
    )


def lowpass(
    trajectory: PoseTrajectory, cutoff_fraction: float = 1.0 / 25.0, order: int = 3
) -> PoseTrajectory:
    """Zero-phase Butterworth low-pass with cut-off ``cutoff_fraction`` x sampling rate.

    Positions are filtered directly. Orientations are filtered as quaternions made
    sign-continuous (so ``q`` and ``-q`` do not alternate) and renormalised afterwards.
    """
    if not 0.0 < cutoff_fraction < 0.5:
        raise DemonstrationError(
            f"cutoff_fraction must be in (0, 0.5) of the sampling rate, got {cutoff_fraction}"
        )
    if not is_uniformly_sampled(trajectory.t):
        trajectory = resample_uniform(trajectory)
    b, a = butter(order, 2.0 * cutoff_fraction)
    # A long odd extension keeps ramps (a start at the origin, a steady cut) free of edge error.
    padlen = min(trajectory.t.shape[0] - 1, round(30.0 / cutoff_fraction))
    positions = filtfilt(b, a, trajectory.positions, axis=0, padlen=padlen)
    quaternions = trajectory.quaternions
    flips = np.cumprod(
        np.where(np.einsum("ni,ni->n", quaternions[1:], quaternions[:-1]) < 0.0, -1.0, 1.0)
    )
    quaternions[1:] *= flips[:, None]
    quaternions = filtfilt(b, a, quaternions, axis=0, padlen=padlen)
    quaternions /= np.linalg.norm(quaternions, axis=1, keepdims=True)
    return PoseTrajectory(trajectory.t, positions, so3.quaternions_to_matrices(quaternions))


def demonstration_constraint_violation(trajectory: PoseTrajectory) -> np.ndarray:
    """Lateral blade velocity ``c^T p_dot`` of a demonstration (4.16), m/s, shape (n,)."""
    velocity = np.gradient(trajectory.positions, trajectory.t, axis=0, edge_order=2)
    return constraint_residual(trajectory.rotations, velocity)


def prepare_demonstration(
    trajectory: PoseTrajectory,
    transform: BladeTransform | None = None,
    segment: tuple[float, float] | None = None,
    cutoff_fraction: float | None = 1.0 / 25.0,
) -> PoseTrajectory:
    """The pipeline of 4.4.2: to the blade frame, select, start at the origin, low-pass.

    Parameters
    ----------
    trajectory : PoseTrajectory
        Tracked sensor poses.
    transform : BladeTransform, optional
        Sensor-to-blade transform; ``None`` means the tracked frame already is the blade.
    segment : (float, float), optional
        Time window in seconds of the cut to keep.
    cutoff_fraction : float or None
        Low-pass cut-off as a fraction of the sampling rate; ``None`` skips filtering.

    Returns
    -------
    PoseTrajectory
    """
    if transform is not None:
        trajectory = sensor_to_blade(trajectory, transform)
    if segment is not None:
        trajectory = select_segment(trajectory, *segment)
    trajectory = subtract_origin(trajectory)
    if cutoff_fraction is not None:
        trajectory = lowpass(trajectory, cutoff_fraction)
    return trajectory
