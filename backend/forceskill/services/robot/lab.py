"""The Robot lab's DMP and medium-classifier experiments (thesis chapters 3 and 4).

Demonstrations (pose trajectories: time in s, positions in m, scalar-last unit quaternions) are
uploaded as CSV ``t,x,y,z,qx,qy,qz,qw`` or JSON, or generated as the numerical example (4.4.1),
and stored. A rollout fits the non-holonomic Cartesian DMP with the numerical example's settings
(100 basis functions, alpha 25, beta 6.25, alpha_s 1) and integrates it regular, constrained
(Udwadia-Kalaba coupling, 4.15-4.19) or optimised (orientation adjusted so f_con = 0), with an
optional new start, goal and tau. The medium experiment runs the SIMULATED two-medium cut.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.robot.demonstration import (
    DemonstrationError,
    PoseTrajectory,
    demonstration_constraint_violation,
)
from forceskill.robot.dmp import DMPError
from forceskill.robot.medium import MediumError, MediumExperimentResult, run_medium_experiment
from forceskill.robot.nonholonomic import NonholonomicDMP, numerical_example, position_rmse
from forceskill.robot.so3 import matrices_to_quaternions, quaternions_to_matrices
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, missing
from forceskill.services.csv_tables import csv_rows
from forceskill.services.errors import InvalidInput
from forceskill.services.pages import keyset_page
from forceskill.services.robot.studies import require_robot_access
from forceskill.storage.models import UserRole
from forceskill.storage.models_robot import RobotDemonstration
from forceskill.storage.queries import Page

CSV_COLUMNS = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")
ROLLOUT_KINDS = ("regular", "constrained", "optimised")
MAX_SAMPLES = 20_000
MAX_ROLLOUT_STEPS = 20_000
MIN_ROLLOUT_STEPS = 10
EXAMPLE_NAME = "Numerical example (thesis 4.4.1)"
MEDIUM_LABEL = "SIMULATED two-medium cut (forceskill.robot.medium), not a measurement"
_CACHE_SIZE = 8
_FITTED: OrderedDict[str, NonholonomicDMP] = OrderedDict()


def _trajectory(t: Any, positions: Any, quaternions: Any) -> PoseTrajectory:
    """A validated pose trajectory, or :class:`InvalidInput` saying what to fix."""
    try:
        t_array = np.asarray(t, dtype=float)
        position_array = np.asarray(positions, dtype=float)
        quaternion_array = np.asarray(quaternions, dtype=float)
    except (TypeError, ValueError) as error:
        raise InvalidInput(f"the demonstration must hold numbers only ({error})") from None
    if t_array.shape[0] > MAX_SAMPLES:
        raise InvalidInput(f"at most {MAX_SAMPLES} samples per demonstration, got {len(t_array)}")
    try:
        return PoseTrajectory.from_quaternions(t_array, position_array, quaternion_array)
    except DemonstrationError as error:
        raise InvalidInput(f"unusable demonstration: {error}") from None


def parse_demonstration_csv(text: str) -> PoseTrajectory:
    """Parse DEMO.csv text (header ``t,x,y,z,qx,qy,qz,qw``; seconds, metres, scalar-last).

    Raises
    ------
    InvalidInput
        Missing or unknown columns, unreadable CSV, a cell that is not a number (with its line),
        or a trajectory that fails validation (NaN, too few samples, non-monotonic time,
        non-unit quaternions).
    """
    rows = []
    for line, cells in csv_rows(text, CSV_COLUMNS):
        try:
            rows.append([float(cells[name]) for name in CSV_COLUMNS])
        except ValueError:
            raise InvalidInput(
                f"CSV line {line}: every cell of {','.join(CSV_COLUMNS)} must be a number",
                details={"line": line},
            ) from None
    if not rows:
        raise InvalidInput("the CSV has a header but no samples")
    table = np.array(rows)
    return _trajectory(table[:, 0], table[:, 1:4], table[:, 4:8])


def trajectory_from_json(
    t: Sequence[float], positions: Sequence[Sequence[float]], quaternions: Sequence[Sequence[float]]
) -> PoseTrajectory:
    """Validate a JSON demonstration: t (n,), positions (n, 3) in m, quaternions (n, 4)."""
    return _trajectory(t, positions, quaternions)


def _samples(trajectory: PoseTrajectory) -> dict[str, Any]:
    return {
        "t": trajectory.t.tolist(),
        "positions": trajectory.positions.tolist(),
        "quaternions": trajectory.quaternions.tolist(),
    }


def create_demonstration(
    session: Session,
    principal: Principal,
    name: str,
    trajectory: PoseTrajectory,
    source: str = "upload",
) -> RobotDemonstration:
    """Store a validated demonstration owned by the caller."""
    require_robot_access(principal)
    name = name.strip()
    if not name:
        raise InvalidInput("a demonstration needs a name")
    row = RobotDemonstration(
        name=name[:120],
        source=source,
        owner_id=principal.user.id,
        n_samples=int(trajectory.t.shape[0]),
        duration_s=float(trajectory.t[-1] - trajectory.t[0]),
        samples=_samples(trajectory),
    )
    session.add(row)
    session.flush()
    audit.record(session, principal.user, "create", "robot_demonstration", row.id, source=source)
    return row


def create_numerical_example(
    session: Session, principal: Principal, dt: float = 0.001
) -> RobotDemonstration:
    """Store the numerical example's demonstration (4.4.1), which violates the constraint."""
    if not 1e-4 <= dt <= 0.05:
        raise InvalidInput(f"dt must be between 0.0001 and 0.05 s, got {dt}")
    t, positions, rotations = numerical_example(dt)
    trajectory = PoseTrajectory(t, positions, rotations)
    return create_demonstration(session, principal, EXAMPLE_NAME, trajectory, source="example")


def list_demonstrations(
    session: Session,
    principal: Principal,
    *,
    page: int = 1,
    page_size: int = 50,
    after: str | None = None,
) -> Page[RobotDemonstration]:
    """The caller's demonstrations (all for admins), newest first; keyset pages `after`."""
    require_robot_access(principal)
    stmt = select(RobotDemonstration)
    if principal.role is not UserRole.ADMIN:
        stmt = stmt.where(RobotDemonstration.owner_id == principal.user.id)
    keys = (RobotDemonstration.id,)
    return keyset_page(
        session, stmt, keys, page=page, page_size=page_size, after=after, descending=True
    )


def get_demonstration(
    session: Session, principal: Principal, demonstration_id: int
) -> RobotDemonstration:
    """A demonstration the caller owns (any for admins); someone else's answers as missing."""
    require_robot_access(principal)
    row = session.get(RobotDemonstration, demonstration_id)
    if row is None or (principal.role is not UserRole.ADMIN and row.owner_id != principal.user.id):
        raise missing("demonstration", demonstration_id)
    return row


def trajectory_of(row: RobotDemonstration) -> PoseTrajectory:
    """The stored demonstration as a pose trajectory."""
    samples = row.samples
    return PoseTrajectory.from_quaternions(
        np.array(samples["t"]), np.array(samples["positions"]), np.array(samples["quaternions"])
    )


def _fitted_dmp(row: RobotDemonstration, trajectory: PoseTrajectory) -> NonholonomicDMP:
    """The DMP fitted to a demonstration, cached by content (fits are deterministic)."""
    digest = hashlib.sha256(json.dumps(row.samples, sort_keys=True).encode()).hexdigest()
    dmp = _FITTED.get(digest)
    if dmp is None:
        try:
            dmp = NonholonomicDMP().fit(trajectory.t, trajectory.positions, trajectory.rotations)
        except DMPError as error:
            raise InvalidInput(f"the DMP cannot be fitted to this demonstration: {error}") from None
        _FITTED[digest] = dmp
        while len(_FITTED) > _CACHE_SIZE:
            _FITTED.popitem(last=False)
    _FITTED.move_to_end(digest)
    return dmp


@dataclass(frozen=True)
class RolloutResult:
    """One rollout and its diagnostics.

    Attributes
    ----------
    kind : {"regular", "constrained", "optimised"}
    t : ndarray, shape (m,)
        Seconds from the start.
    positions : ndarray, shape (m, 3)
        Metres.
    rotations : ndarray, shape (m, 3, 3)
    residual : ndarray, shape (m,)
        ``c^T p_dot`` (4.16), m/s.
    position_rmse_m : float
        RMSE to the demonstration at the same phase (rollout time scaled by duration / tau).
    max_residual_m_per_s : float
    rollout_seconds : float
        Wall-clock time of the integration.
    """

    kind: str
    t: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    residual: np.ndarray
    position_rmse_m: float
    max_residual_m_per_s: float
    rollout_seconds: float

    def summary(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "samples": int(self.t.shape[0]),
            "duration_s": float(self.t[-1]),
            "position_rmse_m": self.position_rmse_m,
            "max_residual_m_per_s": self.max_residual_m_per_s,
            "rollout_seconds": self.rollout_seconds,
        }


@dataclass(frozen=True)
class DmpExperiment:
    """A demonstration with its own constraint violation and the requested rollouts."""

    demonstration: PoseTrajectory
    demonstration_residual: np.ndarray
    rollouts: list[RolloutResult]


def _vector(name: str, value: Sequence[float] | None) -> np.ndarray | None:
    if value is None:
        return None
    array = np.asarray(value, dtype=float)
    if array.shape != (3,) or not np.all(np.isfinite(array)):
        raise InvalidInput(f"{name} must be three finite numbers (x, y, z in m), got {value}")
    return array


@dataclass(frozen=True)
class RolloutPlan:
    """Checked rollout settings of a demonstration: what :func:`run_rollouts` integrates."""

    kinds: tuple[str, ...]
    step: float
    tau: float | None
    tau_used: float
    start: np.ndarray | None
    goal: np.ndarray | None


def plan_rollouts(
    row: RobotDemonstration,
    kinds: Sequence[str] = ROLLOUT_KINDS,
    *,
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
    tau: float | None = None,
    dt: float | None = None,
) -> RolloutPlan:
    """Check rollout settings against a stored demonstration (fast: nothing is integrated), so
    a request is refused at once, before a job is queued.

    Raises
    ------
    InvalidInput
        Unknown kind, malformed start/goal, tau or dt out of range, too many steps.
    """
    unknown = [k for k in kinds if k not in ROLLOUT_KINDS]
    if unknown or not kinds:
        raise InvalidInput(f"rollout kinds must be among {', '.join(ROLLOUT_KINDS)}, got {unknown}")
    trajectory = trajectory_of(row)
    duration = float(trajectory.t[-1] - trajectory.t[0])
    step = float(np.median(np.diff(trajectory.t))) if dt is None else float(dt)
    tau_used = duration if tau is None else float(tau)
    if not (np.isfinite(step) and 1e-5 <= step <= 0.1):
        raise InvalidInput(f"dt must be between 1e-05 and 0.1 s, got {step}")
    if not (np.isfinite(tau_used) and tau_used > 0):
        raise InvalidInput(f"tau must be a positive number of seconds, got {tau}")
    if tau_used < MIN_ROLLOUT_STEPS * step:
        raise InvalidInput(
            f"tau = {tau_used:g} s is shorter than {MIN_ROLLOUT_STEPS} steps of {step:g} s"
        )
    if tau_used / step > MAX_ROLLOUT_STEPS:
        raise InvalidInput(
            f"tau / dt gives {tau_used / step:.0f} steps; at most {MAX_ROLLOUT_STEPS} per rollout"
        )
    return RolloutPlan(tuple(dict.fromkeys(kinds)), step, tau, tau_used,
                       _vector("start", start), _vector("goal", goal))  # fmt: skip


def run_rollouts(
    row: RobotDemonstration,
    kinds: Sequence[str] = ROLLOUT_KINDS,
    *,
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
    tau: float | None = None,
    dt: float | None = None,
) -> DmpExperiment:
    """Fit the DMP to a stored demonstration and roll it out in each requested kind.

    Parameters
    ----------
    kinds : sequence of {"regular", "constrained", "optimised"}
    start, goal : (3,) in m, optional
        New start and goal positions (2.14); default the demonstrated ones.
    tau : float, optional
        Temporal scaling (2.14-2.16), seconds; default the demonstrated duration.
    dt : float, optional
        Integration step; default the demonstration's median step.

    Raises
    ------
    InvalidInput
        As :func:`plan_rollouts`, or a rollout that fails to integrate.
    """
    plan = plan_rollouts(row, kinds, start=start, goal=goal, tau=tau, dt=dt)
    trajectory = trajectory_of(row)
    duration = float(trajectory.t[-1] - trajectory.t[0])
    dmp = _fitted_dmp(row, trajectory)
    relative_t = trajectory.t - trajectory.t[0]
    results = []
    for kind in plan.kinds:
        began = time.perf_counter()
        try:
            rollout = dmp.rollout(
                kind, dt=plan.step, start=plan.start, goal=plan.goal, tau=plan.tau
            )
        except DMPError as error:
            raise InvalidInput(f"the {kind} rollout failed: {error}") from None
        elapsed = time.perf_counter() - began
        path = rollout.trajectory
        results.append(
            RolloutResult(
                kind=kind,
                t=path.t,
                positions=path.position,
                rotations=path.rotation,
                residual=rollout.residual,
                position_rmse_m=position_rmse(
                    path.t * duration / plan.tau_used,
                    path.position,
                    relative_t,
                    trajectory.positions,
                ),
                max_residual_m_per_s=float(np.max(np.abs(rollout.residual))),
                rollout_seconds=elapsed,
            )
        )
    return DmpExperiment(trajectory, demonstration_constraint_violation(trajectory), results)


def quaternions_of(rotations: np.ndarray) -> np.ndarray:
    """Scalar-last quaternions of rotation matrices (n, 3, 3) -> (n, 4)."""
    return matrices_to_quaternions(rotations)


def rotations_of(quaternions: Sequence[Sequence[float]]) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of scalar-last quaternions (n, 4): a stored path again."""
    return quaternions_to_matrices(np.asarray(quaternions, dtype=float))


def medium_experiment(
    seed: int = 0, n_boundaries: int = 200, n_training_traces: int = 111
) -> MediumExperimentResult:
    """The SIMULATED two-medium experiment of chapter 3: open- against closed-loop success.

    Raises
    ------
    InvalidInput
        Counts out of range (20-1000 boundaries, 20-300 training traces).
    """
    if not 20 <= n_boundaries <= 1000:
        raise InvalidInput(f"n_boundaries must be between 20 and 1000, got {n_boundaries}")
    if not 20 <= n_training_traces <= 300:
        raise InvalidInput(f"n_training_traces must be between 20 and 300, got {n_training_traces}")
    try:
        return run_medium_experiment(n_training_traces, n_boundaries, random_state=seed)
    except MediumError as error:
        raise InvalidInput(str(error)) from None
