"""Use case: fit a non-holonomic DMP to a DEMO.csv pose trajectory and summarise a rollout.

DEMO.csv has a header and the columns ``t, x, y, z, qx, qy, qz, qw`` (seconds, metres,
scalar-last unit quaternion as scipy writes it). Nothing is stored.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np

from forceskill.robot.demonstration import (
    PoseTrajectory,
    demonstration_constraint_violation,
)
from forceskill.robot.dmp import DMPError
from forceskill.robot.nonholonomic import NonholonomicDMP, numerical_example, position_rmse
from forceskill.robot.so3 import matrices_to_quaternions
from forceskill.services.errors import InvalidInput
from forceskill.services.robot.lab import parse_demonstration_csv
from forceskill.services.text_out import spreadsheet_row

DEMO_COLUMNS = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")
CONSTRAINTS = ("nonholonomic",)


def read_demo_csv(path: str | Path) -> PoseTrajectory:
    """Parse and validate a DEMO.csv file (the same format the REST upload takes).

    Raises
    ------
    InvalidInput
        An unreadable file, missing columns, unparsable numbers, or a demonstration that fails
        validation.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise InvalidInput(f"cannot read {path}: {error}") from error
    try:
        return parse_demonstration_csv(text)
    except InvalidInput as error:
        raise InvalidInput(f"{path.name}: {error.message}", details=error.details) from error


def run_dmp_file(path: str | Path, constraint: str | None, optimise: bool) -> dict:
    """Fit the DMP of the numerical example's settings and roll out once.

    Parameters
    ----------
    path : str or Path
        DEMO.csv.
    constraint : {"nonholonomic"} or None
        ``None`` rolls out the regular DMP.
    optimise : bool
        With the constraint, adjust the orientation so that ``f_con = 0``.

    Returns
    -------
    dict
        ``mode``, ``samples``, ``duration_s``, ``position_rmse`` (m, to the demonstration),
        ``max_constraint_residual`` (max ``|c^T p_dot|``, m/s), ``demonstration_max_residual``,
        ``rollout_seconds`` (wall-clock time of the rollout).
    """
    if constraint is not None and constraint not in CONSTRAINTS:
        raise InvalidInput(f"unknown constraint {constraint!r}; choose one of {CONSTRAINTS}")
    if optimise and constraint is None:
        raise InvalidInput("--optimise needs --constraint nonholonomic")
    mode = "regular" if constraint is None else ("optimised" if optimise else "constrained")
    demo = read_demo_csv(path)
    dt = float(np.median(np.diff(demo.t)))
    try:
        dmp = NonholonomicDMP().fit(demo.t, demo.positions, demo.rotations)
        started = time.perf_counter()
        rollout = dmp.rollout(mode, dt=dt)
        elapsed = time.perf_counter() - started
    except DMPError as error:
        raise InvalidInput(str(error)) from error
    trajectory = rollout.trajectory
    demo_residual = demonstration_constraint_violation(demo)
    return {
        "mode": mode,
        "samples": int(demo.t.shape[0]),
        "duration_s": float(demo.t[-1] - demo.t[0]),
        "position_rmse": position_rmse(trajectory.t, trajectory.position, demo.t, demo.positions),
        "max_constraint_residual": float(np.max(np.abs(rollout.residual))),
        "demonstration_max_residual": float(np.max(np.abs(demo_residual))),
        "rollout_seconds": elapsed,
    }


def write_numerical_example_csv(path: str | Path, dt: float = 0.001) -> Path:
    """Write the demonstration of the numerical example (4.4.1) as a DEMO.csv file."""
    path = Path(path)
    t, positions, rotations = numerical_example(dt)
    quaternions = matrices_to_quaternions(rotations)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(DEMO_COLUMNS)
        for row in np.column_stack([t, positions, quaternions]):
            writer.writerow(spreadsheet_row([float(value) for value in row]))
    return path
