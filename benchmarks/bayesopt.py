"""Acceptance benchmark of the rho optimisation loop against the SIMULATED phantom (issue 7).

Run: ``python3 benchmarks/bayesopt.py [--seeds 50] [--phantom-seeds 6]``.

Objective. ``g(rho)`` is a force-model quantity (Smoothness, or an expert's 1-NN predicted
score) of a simulated trial generated at ``rho`` (12 incisions: six excisions, upper and lower
arc each), averaged over a fixed set of phantom seeds. A phantom seed fixes the trajectory
innovations and the phantom's events and noise (common random numbers), so ``g`` is one
deterministic function of rho: the difference between two rhos comes from rho, not from
re-drawn noise, and the grid-search optimum is well defined. Grid search, Bayesian optimisation
and the random baseline evaluate this same ``g`` on the same 91-point grid over [1, 10] (BO
maximises expected improvement on that grid), so values are memoised and computed once.

Prints, over ``--seeds`` study seeds (a seed changes the BO initial design and the random
draws): how often the best rho found in 6 evaluations lies within 0.5 of the grid optimum, the
mean best value and regret of BO and of 6 random evaluations and their ratio; Pearson r of rho
against every feature over the grid (thesis Fig. 6.6); and the optimal rho per expert for the
predicted expert-score objective (1-NN on Amplitude and Consistency, thesis 6.3.2).

The phantom's newtons are compared with the reference cohort's normalised forces through the
fixed scale :data:`FORCE_SCALE_N` (the phantom is calibrated so its mean force matches the
cohort's mean normalised force). The benchmark, not the ``robot`` library, imports the force
model (``forceskill.analysis``).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from itertools import pairwise

import numpy as np
from scipy import stats

from forceskill.analysis.experts import NEAREST
from forceskill.analysis.features import FEATURE_NAMES
from forceskill.analysis.force_model import fit_force_model
from forceskill.analysis.pipeline import ReferenceModel, build_reference
from forceskill.reference_data import EXPERTS, load_trials
from forceskill.robot.bayesopt import (
    BayesOptSettings,
    expert_score_objective,
    feature_objective,
    run_study,
)
from forceskill.robot.phantom import simulate_trial
from forceskill.robot.sawing import SawingModel, elliptical_arc, make_demonstrations

N_ITER = 6
TOLERANCE = 0.5
N_EXCISIONS = 6
FORCE_SCALE_N = 1.0


class SimulatedTrials:
    """Force-model coordinates of simulated trials at rho, one per phantom seed (memoised)."""

    def __init__(self, reference: ReferenceModel, phantom_seeds: int) -> None:
        self.reference = reference
        self.model = SawingModel().fit(make_demonstrations(random_state=0))
        self.nominals = [
            elliptical_arc(arc) for _ in range(N_EXCISIONS) for arc in ("upper", "lower")
        ]
        self.phantom_seeds = range(phantom_seeds)
        self._cache: dict[float, list[dict[str, float]]] = {}

    def trial(self, rho: float, seed: int) -> np.ndarray:
        """Force profiles (12, 120) in newtons of one SIMULATED trial; seed fixes randomness."""
        trajectory_seeds = np.random.SeedSequence([seed, 1]).spawn(len(self.nominals))
        trajectories = [
            self.model.generate(rho, nominal, np.random.default_rng(s))
            for nominal, s in zip(self.nominals, trajectory_seeds, strict=True)
        ]
        return simulate_trial(trajectories, random_state=seed)

    def coordinates(self, rho: float) -> list[dict[str, float]]:
        """Features, PCs and parameters of the trial at rho, per phantom seed."""
        rho = float(rho)
        if rho not in self._cache:
            settings = self.reference.fit_settings
            self._cache[rho] = [
                self.reference.coordinates(
                    fit_force_model(
                        self.trial(rho, s) / FORCE_SCALE_N, **settings
                    ).parameter_vector()
                )
                for s in self.phantom_seeds
            ]
        return self._cache[rho]

    def averaged(self, rho: float) -> dict[str, float]:
        """Coordinates at rho averaged over the phantom seeds (the objective's features)."""
        runs = self.coordinates(rho)
        return {key: float(np.mean([c[key] for c in runs])) for key in runs[0]}


def expert_objective(simulated: SimulatedTrials, expert: str) -> Callable[[float], float]:
    """The expert's 1-NN predicted score of the seed-averaged coordinates at rho (6.3.2)."""
    nearest = next(p for p in simulated.reference.predictors[expert] if p.method == NEAREST)
    return expert_score_objective(simulated.averaged, lambda c: nearest.predict(c).value)


def random_search(objective: Callable[[float], float], grid: np.ndarray, seed: int) -> float:
    """Best rho among N_ITER uniform random grid points."""
    rhos = np.random.default_rng(seed).choice(grid, size=N_ITER)
    return float(rhos[int(np.argmax([objective(r) for r in rhos]))])


def compare(
    objective: Callable[[float], float], n_seeds: int, settings: BayesOptSettings
) -> tuple[float, bool]:
    """Print BO against random search; returns BO's success share and whether it beats random."""
    grid = settings.grid
    values = np.array([objective(r) for r in grid])
    optimum, best = float(grid[int(np.argmax(values))]), float(values.max())
    print(f"  grid-search optimum rho* = {optimum:.2f}, g(rho*) = {best:+.3f}")
    found = {
        "BO": [run_study(objective, N_ITER, seed, settings).best_rho for seed in range(n_seeds)],
        "random": [random_search(objective, grid, 10_000 + seed) for seed in range(n_seeds)],
    }
    regret, success = {}, {}
    for name, rhos in found.items():
        rhos = np.array(rhos)
        success[name] = float(np.mean(np.abs(rhos - optimum) <= TOLERANCE + 1e-9))
        mean_value = float(np.mean([objective(r) for r in rhos]))
        regret[name] = best - mean_value
        print(
            f"  {name:>6} ({N_ITER} evaluations): within {TOLERANCE} of rho* in "
            f"{100 * success[name]:.0f} % of {n_seeds} seeds; mean best g = {mean_value:+.3f}, "
            f"mean regret = {regret[name]:.3f}"
        )
    ratio = regret["BO"] / regret["random"] if regret["random"] > 0 else float("nan")
    print(f"  mean regret ratio BO / random = {ratio:.3f} (< 1: BO better)")
    return success["BO"], regret["BO"] < regret["random"]


def intervals(rhos: np.ndarray, step: float) -> str:
    """Sorted grid points as contiguous intervals, e.g. ``[1.0, 2.1] [4.6, 6.0]``."""
    runs, start = [], rhos[0]
    for previous, current in pairwise(rhos):
        if current - previous > 1.5 * step:
            runs.append((start, previous))
            start = current
    runs.append((start, rhos[-1]))
    return " ".join(f"[{a:.1f}, {b:.1f}]" for a, b in runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50, help="study seeds (>= 50 for acceptance)")
    parser.add_argument("--phantom-seeds", type=int, default=6, help="phantom seeds per rho")
    args = parser.parse_args()
    settings = BayesOptSettings()
    print(f"SIMULATED phantom, BO settings {settings.to_dict()}")

    start = time.perf_counter()
    reference = build_reference(load_trials())
    print(f"reference {reference.version} built in {time.perf_counter() - start:.1f} s")
    simulated = SimulatedTrials(reference, args.phantom_seeds)
    start = time.perf_counter()
    for rho in settings.grid:
        simulated.coordinates(rho)
    print(
        f"grid: {settings.grid_size} rho x {args.phantom_seeds} phantom seeds "
        f"in {time.perf_counter() - start:.1f} s"
    )

    print("\nObjective: Smoothness (thesis 6.4, Fig. 6.4)")
    smoothness = feature_objective(simulated.averaged, "smoothness")
    print(
        "  g over rho: " + ", ".join(f"{r:.0f}:{smoothness(r):+.2f}" for r in settings.grid[::10])
    )
    success, beats_random = compare(smoothness, args.seeds, settings)
    verdict = "PASS" if success >= 0.8 and beats_random and args.seeds >= 50 else "FAIL"
    print(f"  acceptance (>= 50 seeds, >= 80 % within {TOLERANCE}, BO beats random): {verdict}")

    print("\nrho against features over the grid (thesis Fig. 6.6)")
    for name in FEATURE_NAMES:
        r, p = stats.pearsonr(settings.grid, [simulated.averaged(x)[name] for x in settings.grid])
        print(f"  {name:<11} Pearson r = {r:+.2f} (p = {p:.1e})")

    print("\nObjective: predicted expert score, 1-NN on (Amplitude, Consistency) (Fig. 6.5)")
    for expert in EXPERTS:
        objective = expert_objective(simulated, expert)
        values = np.array([objective(r) for r in settings.grid])
        plateau = settings.grid[values == values.max()]
        bo = [run_study(objective, N_ITER, seed, settings) for seed in range(args.seeds)]
        bo_rhos = np.array([b.best_rho for b in bo])
        on_plateau = np.mean(np.isin(bo_rhos, plateau))
        print(
            f"  expert {expert}: grid max score {values.max():.2f} on rho in "
            f"{intervals(plateau, settings.grid[1] - settings.grid[0])}; "
            f"BO seed 0 optimal rho = {bo[0].best_rho:.1f} (score {bo[0].best_value:.2f}); "
            f"median BO rho over seeds {np.median(bo_rhos):.1f}, "
            f"{100 * on_plateau:.0f} % of seeds on the maximum"
        )


if __name__ == "__main__":
    main()
