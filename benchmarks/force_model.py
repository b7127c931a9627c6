"""Wall time of the deterministic multi-start force-model fit against the published recipe.

Both are measured in the same run on the 18 reference trials:

- baseline: one unseeded ``GaussianHMM(n_components=2)`` per trial with hmmlearn's defaults
  (k-means init, ``n_iter=10``, ``tol=1e-2``), as the published analysis fitted them;
- ours: ``fit_force_model`` with its defaults (8 seeded starts, EM to ``tol=1e-4``, SQUAREM
  after the screening).

Prints the median of several alternating repetitions, the ratio (goal <= 0.5), how each
trial's likelihood compares with the best of 20 seeded default hmmlearn fits (the goal: at least
as good on every trial) and with the best of 20 seeded hmmlearn fits run to our tolerance, and
the throughput of fitting 1,000 synthetic trials on all cores.
BLAS/OpenMP pools are limited to one thread for both sides: on a shared machine hmmlearn's
k-means init otherwise spins threads and the baseline becomes several times slower.

Run: ``python3 benchmarks/force_model.py [--repeats 5] [--synthetic 1000]``.
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing
import os
import statistics
import time

import numpy as np
from hmmlearn.hmm import GaussianHMM
from threadpoolctl import threadpool_limits

from forceskill.analysis.force_model import fit_force_model, sample_profiles
from forceskill.analysis.maxwell import virtual_velocity
from forceskill.reference_data import SAMPLE_RATE_HZ, load_trials

DT = 1.0 / SAMPLE_RATE_HZ
WINDOW = 120
GOAL_RATIO = 0.5  # issue 28: the cohort fit's CPU time at most half the published recipe's


def published_fit(profiles: np.ndarray) -> float:
    """One default, unseeded hmmlearn fit of a trial; returns its log-likelihood."""
    v = virtual_velocity(profiles[:, :WINDOW], DT)
    x, lengths = v.reshape(-1, 1), [v.shape[1]] * v.shape[0]
    return GaussianHMM(n_components=2).fit(x, lengths).score(x, lengths)


def best_seeded_fit(profiles: np.ndarray, seeds: int, settings: dict[str, float]) -> float:
    """The best log-likelihood of ``seeds`` seeded hmmlearn fits with ``settings``."""
    v = virtual_velocity(profiles[:, :WINDOW], DT)
    x, lengths = v.reshape(-1, 1), [v.shape[1]] * v.shape[0]
    return max(
        GaussianHMM(n_components=2, random_state=seed, **settings).fit(x, lengths).score(x, lengths)
        for seed in range(seeds)
    )


def our_fit(profiles: np.ndarray) -> float:
    return fit_force_model(profiles).loglik


def interleaved_cohort_times(
    profiles: list[np.ndarray], repeats: int
) -> tuple[dict[str, list[float]], dict[str, list[float]], dict[str, list[float]]]:
    """Per repeat, the cohort's total wall and CPU time of each method, fitted trial by trial
    alternately so both see the same machine load; plus the last log-likelihoods."""
    wall = {"published": [], "ours": []}
    cpu = {"published": [], "ours": []}
    logliks: dict[str, list[float]] = {"published": [], "ours": []}
    methods = {"published": published_fit, "ours": our_fit}
    for _ in range(repeats):
        totals = {name: [0.0, 0.0] for name in methods}
        logliks = {name: [] for name in methods}
        for p in profiles:
            for name, method in methods.items():
                start_wall, start_cpu = time.perf_counter(), time.process_time()
                logliks[name].append(method(p))
                totals[name][0] += time.perf_counter() - start_wall
                totals[name][1] += time.process_time() - start_cpu
        for name in methods:
            wall[name].append(totals[name][0])
            cpu[name].append(totals[name][1])
    return wall, cpu, logliks


def synthetic_trials(n: int) -> list[np.ndarray]:
    """``n`` trials of 12 incisions drawn from the reference fits, cycling through them."""
    fits = [fit_force_model(t.profiles) for t in load_trials()]
    return [
        sample_profiles(fits[i % len(fits)], 12, WINDOW, random_state=i).force for i in range(n)
    ]


def _quiet_worker() -> None:
    logging.basicConfig(level=logging.ERROR)
    threadpool_limits(limits=1)


def _fit_one(profiles: np.ndarray) -> float:
    return fit_force_model(profiles).loglik


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--synthetic", type=int, default=1000)
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    logging.getLogger("hmmlearn").setLevel(logging.ERROR)

    profiles = [t.profiles for t in load_trials()]
    with threadpool_limits(limits=1):
        interleaved_cohort_times(profiles[:2], 1)  # warm up imports and caches
        wall, cpu, logliks = interleaved_cohort_times(profiles, args.repeats)
    gain = np.array(logliks["ours"]) - np.array(logliks["published"])
    print(f"reference cohort: {len(profiles)} trials, median of {args.repeats} interleaved runs")
    for label, times in (("wall", wall), ("cpu", cpu)):
        base, ours = statistics.median(times["published"]), statistics.median(times["ours"])
        ratio = ours / base
        verdict = "met" if ratio <= GOAL_RATIO else "NOT met"
        print(
            f"  {label}: published (1 unseeded start, hmmlearn defaults) {base:.3f} s, "
            f"forceskill (8 seeded starts, tol 1e-4) {ours:.3f} s, "
            f"ratio {ratio:.2f} (goal <= {GOAL_RATIO}: {verdict})"
        )
    print(
        f"  log-likelihood gain over the last published run: min {gain.min():.3f}, "
        f"median {np.median(gain):.3f}, max {gain.max():.3f}; "
        f"{int(np.sum(gain >= 0))}/{gain.size} trials at least as good"
    )

    for label, settings in (("default", {}), ("run to tol 1e-4", {"n_iter": 1000, "tol": 1e-4})):
        with threadpool_limits(limits=1):
            margin = np.array([our_fit(p) - best_seeded_fit(p, 20, settings) for p in profiles])
        verdict = "met" if np.all(margin >= 0) else "NOT met"
        print(
            f"  against the best of 20 seeded hmmlearn fits ({label}): "
            f"{int(np.sum(margin >= 0))}/{margin.size} trials at least as good, "
            f"worst margin {margin.min():+.4f} nats (goal: every trial: {verdict})"
        )

    trials = synthetic_trials(args.synthetic)
    cores = os.cpu_count() or 1
    start = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(cores, _quiet_worker) as pool:
        pool.map(_fit_one, trials, chunksize=max(1, len(trials) // (4 * cores)))
    elapsed = time.perf_counter() - start
    print(
        f"synthetic: {len(trials)} trials x 12 incisions on {cores} cores in {elapsed:.1f} s "
        f"= {len(trials) / elapsed:.1f} trials/s (including worker start-up)"
    )


if __name__ == "__main__":
    main()
