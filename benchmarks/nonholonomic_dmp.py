"""Optimised non-holonomic DMP rollout: closed-form orientation against scipy BFGS per step.

Runs the numerical example of thesis section 4.4.1 (100 basis functions, tau = 1, alpha = 25,
beta = 6.25, alpha_s = 1, dt = 1 ms) and, in the same run, the baselines that solve the
f_con = 0 orientation problem with scipy BFGS at every step: on the thesis' loss |f_con| and on
its smooth square |f_con|^2. Prints CPU times, ratios, position errors, constraint forces and
residuals, and real-time factors at 1 kHz.

    python3 benchmarks/nonholonomic_dmp.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from forceskill.robot.cartesian_dmp import CartesianStepState
from forceskill.robot.nonholonomic import (
    NonholonomicDMP,
    align_blade_with_velocity,
    bfgs_orientation_adjustment,
    numerical_example,
    position_rmse,
)

DT = 0.001


def best_time(function, repeats: int) -> tuple[float, object]:
    """Minimum CPU time of this process over ``repeats`` calls, and the last result.

    CPU time rather than wall time, so other load on a shared machine does not distort the
    comparison; on an idle machine the two agree.
    """
    best, result = np.inf, None
    for _ in range(repeats):
        started = time.process_time()
        result = function()
        best = min(best, time.process_time() - started)
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--repeats", type=int, default=6, help="timing repeats, best kept (bfgs: a third)"
    )
    args = parser.parse_args()

    t, positions, rotations = numerical_example(DT)
    dmp = NonholonomicDMP(n_basis=100, alpha=25.0, beta=6.25, alpha_s=1.0).fit(
        t, positions, rotations
    )
    regular = dmp.rollout("regular", dt=DT)
    analytic_time, analytic = best_time(lambda: dmp.rollout("optimised", dt=DT), args.repeats)
    baselines = {}
    for solver in ("bfgs", "bfgs-squared"):
        baselines[solver] = best_time(
            lambda solver=solver: dmp.rollout("optimised", dt=DT, solver=solver),
            max(1, args.repeats // 6),
        )
    duration = float(analytic.trajectory.t[-1])
    steps = len(analytic.trajectory.t) - 1

    # The solvers alone, on the very same step problems of one rollout.
    states: list[CartesianStepState] = []

    def record(state: CartesianStepState) -> np.ndarray:
        states.append(state)
        velocity = state.velocity + state.dt * state.acceleration
        return align_blade_with_velocity(state.rotation_next, velocity)

    dmp.cartesian_dmp_.rollout(
        DT,
        start_velocity=analytic.trajectory.velocity[0],
        orientation_adjustment=record,
    )
    solve_analytic, _ = best_time(
        lambda: [
            align_blade_with_velocity(s.rotation_next, s.velocity + s.dt * s.acceleration)
            for s in states
        ],
        args.repeats,
    )
    solve_bfgs = {
        objective: best_time(
            lambda objective=objective: [bfgs_orientation_adjustment(s, objective) for s in states],
            1,
        )[0]
        for objective in ("norm", "squared")
    }

    def summary(name: str, rollout, seconds: float) -> None:
        rmse = position_rmse(rollout.trajectory.t, rollout.trajectory.position, t, positions)
        drift = np.abs(rollout.trajectory.position - regular.trajectory.position).max()
        residual = np.abs(rollout.residual).max()
        force = np.linalg.norm(rollout.constraint_force, axis=1).max()
        print(
            f"{name:>12}: {seconds * 1e3:9.1f} ms  rmse to demo {rmse:.9f} m  "
            f"max |p - p_regular| {drift:.2e} m  max |f_con| {force:.1e} m/s^2  "
            f"max |c^T p_dot| {residual:.1e}"
            f" m/s  real-time factor {duration / seconds:7.2f}x (CPU time)"
        )

    print(f"numerical example 4.4.1: {steps} steps of {DT * 1e3:g} ms ({duration:g} s of motion)")
    summary("analytic", analytic, analytic_time)
    for solver, (seconds, rollout) in baselines.items():
        summary(solver, rollout, seconds)
    for solver, (seconds, _) in baselines.items():
        print(f"rollout speed-up ({solver} / analytic): {seconds / analytic_time:.1f}x")
    print(f"orientation solve per step: analytic {solve_analytic / steps * 1e6:.1f} us")
    for objective, seconds in solve_bfgs.items():
        print(
            f"  bfgs on the {objective} of f_con: {seconds / steps * 1e6:.1f} us, "
            f"ratio {seconds / solve_analytic:.0f}x"
        )


if __name__ == "__main__":
    main()
