"""Bayesian optimisation of rho against the SIMULATED phantom: BO vs random vs grid (issue 14).

Run: ``python3 benchmarks/bayesopt.py [--seeds 50] [--phantom-seeds 3] [--grid-size 37]``.

Objectives (the phantom report's, thesis 6.3.2): Smoothness, and each expert's 1-NN
predicted score, of the seed-averaged force-model coordinates of the simulated trials at rho
(12 incisions each; phantom seeds 0 .. phantom_seeds - 1 as a simulated study uses them). A
phantom seed fixes every random number (common random numbers), so each objective is one
deterministic function of rho on the grid and its grid optimum is well defined; values are
computed once per grid point and shared by all three methods.

Methods, each with 6 evaluations except the grid: BO (ask/tell, GP + expected improvement on the
same grid over [1, 10]), random search (6 uniform grid points) and the full grid search (the
reference). Both settings modes run: "thesis" (its generator, start at rho = 1, epsilon = 2 in
the objective's units) and "forceskill" (the documented departures: forward-backward filter,
rho -> (a1, a2, c, log sigma), a 3-point Latin hypercube start, epsilon 0.01 standardised).

Prints per mode and objective, over ``--seeds`` study seeds (a seed changes the BO initial design
in forceskill mode and the random draws): the grid optimum and its plateau, the mean regret
``g(rho*) - g(best found)`` of BO and random, and how often each ends within 0.5 of the grid
optimum (distance to the nearest grid point on the maximum: 1-NN scores are plateaus).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from forceskill.robot.bayesopt import BayesOptSettings, run_study
from forceskill.services.assessment.fitting import shipped_reference
from forceskill.services.robot import objectives, phantom_report
from forceskill.services.robot.objectives import SETTINGS_MODES, THESIS, ObjectiveSpec

N_ITER = 6
TOLERANCE = 0.5


def settings_for(mode: str, grid_size: int) -> BayesOptSettings:
    """The optimiser settings of a settings mode on the benchmark's grid over [1, 10]."""
    if mode == THESIS:
        return BayesOptSettings.thesis(grid_size=grid_size)
    return BayesOptSettings(grid_size=grid_size)


def random_search(objective: Callable[[float], float], grid: np.ndarray, seed: int) -> float:
    """Best rho among N_ITER uniform random grid points."""
    rhos = np.random.default_rng(seed).choice(grid, size=N_ITER)
    return float(rhos[int(np.argmax([objective(r) for r in rhos]))])


def compare(
    name: str, values: np.ndarray, settings: BayesOptSettings, n_seeds: int
) -> dict[str, float]:
    """Print BO, random and grid on one objective given its values on the grid."""
    grid = settings.grid
    lookup = {round(float(r), 9): float(v) for r, v in zip(grid, values, strict=True)}

    def objective(rho: float) -> float:
        return lookup[round(float(rho), 9)]

    best = float(values.max())
    on_max = grid[np.isclose(values, best)]
    optimum = float(grid[int(np.argmax(values))])
    found = {
        "BO": [run_study(objective, N_ITER, seed, settings).best_rho for seed in range(n_seeds)],
        "random": [random_search(objective, grid, 10_000 + seed) for seed in range(n_seeds)],
    }
    plateau = f"[{on_max.min():.2f}, {on_max.max():.2f}]" if len(on_max) > 1 else ""
    print(f"  {name}: grid optimum rho* = {optimum:.2f} {plateau} g(rho*) = {best:+.3f}")
    result = {}
    for method, rhos in found.items():
        rhos = np.array(rhos)
        distance = np.min(np.abs(rhos[:, None] - on_max[None, :]), axis=1)
        within = float(np.mean(distance <= TOLERANCE + 1e-9))
        regret = float(np.mean([best - objective(r) for r in rhos]))  # each term >= 0
        result[f"{method}_within"], result[f"{method}_regret"] = within, regret
        print(
            f"    {method:>6} ({N_ITER} evaluations): mean regret {regret:.3f}, within "
            f"{TOLERANCE} of rho* in {100 * within:.0f} % of {n_seeds} seeds, "
            f"median best rho {np.median(rhos):.2f}"
        )
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50, help="study seeds")
    parser.add_argument("--phantom-seeds", type=int, default=3, help="trials per evaluation")
    parser.add_argument("--grid-size", type=int, default=37, help="rho grid over [1, 10]")
    args = parser.parse_args()
    print("SIMULATED phantom (forceskill.robot.phantom), not a measurement")
    started = time.perf_counter()
    reference = shipped_reference()
    experts = objectives.expert_codes(reference)
    specs = [ObjectiveSpec("feature", "smoothness", {})]
    specs += [ObjectiveSpec("expert", code, {}) for code in experts]
    for mode in SETTINGS_MODES:
        settings = settings_for(mode, args.grid_size)
        print(f"\n{mode} settings: {settings.to_dict()}")
        start = time.perf_counter()
        measured = phantom_report.measure(reference, settings.grid, range(args.phantom_seeds), mode)
        means = [measured.mean(i) for i in range(len(settings.grid))]
        print(
            f"  grid: {len(settings.grid)} rho x {args.phantom_seeds} phantom seeds in "
            f"{time.perf_counter() - start:.0f} s"
        )
        summary = []
        for spec in specs:
            values = np.array([objectives.objective_value(spec, c, reference) for c in means])
            summary.append(compare(spec.label, values, settings, args.seeds))
        bo = np.mean([s["BO_regret"] for s in summary])
        rnd = np.mean([s["random_regret"] for s in summary])
        print(
            f"  {mode}: mean regret over objectives BO {bo:.3f}, random {rnd:.3f}; BO within "
            f"{TOLERANCE} in {100 * np.mean([s['BO_within'] for s in summary]):.0f} % of runs"
        )
    print(f"\ntotal {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
