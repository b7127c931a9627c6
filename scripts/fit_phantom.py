"""Fit the SIMULATED phantom's free parameters to the thesis' chapter 6 numbers.

Run: ``nice -n 10 python3 scripts/fit_phantom.py [--seeds 20] [--from start] [--sobol 0]
[--evaluations 60] [--holdout 80] [--workers 2] [--write]``. The defaults repeat the search that
gave the stored FITTED values (471 s on two cores in that run), then judge the result;
``--sobol 40`` adds a global design, as in the run that found :data:`START`. ``--seeds 40 --from
fitted``, ``--seeds 40 --sobol 40 --evaluations 90`` and ``--seeds 100 --from fitted`` are the
refits that were not better on fresh seeds (docs/reproduction.md, chapter 6).

Targets (thesis 6.4, Figs. 6.4-6.6, measured on the real robot): Pearson r of rho against
Smoothness +0.74, Consistency +0.82, Confidence +0.78, Energy +0.58 and Amplitude ~ 0 (not
significant); every expert's 1-NN predicted score best at higher rho, expert A's near rho = 6.

Each cost evaluation runs the full pipeline (sawing generator -> SIMULATED robot and phantom ->
force -> HMM fit -> features on the shipped reference) on rho = 1, 2, ..., 7 with ``--seeds``
phantom seeds (100, 101, ...: disjoint from the report's seeds 0, 1, ..., so the report is an
out-of-sample check) in BOTH settings modes, and sums over the two modes (:func:`mode_cost`):

* per feature ``(r - r*)^2 + 4 max(0, |r - r*| - 0.15)^2`` (r* = 0 for Amplitude): squared
  distance, steeper once a value nears the 0.25 tolerance;
* per expert a smooth stand-in for the optimum checks (:func:`optimum_cost`): the 1-NN score
  relaxed to a soft nearest neighbour, its soft arg-max over rho pushed to rho >= 4.5 (to 6 for
  expert A) and its gain over rho = 1 to at least half a point;
* 0.25 per failed discrete optimum check of the report.

Search: :data:`START`, with ``--sobol`` also a scrambled Sobol design (seeded, so a rerun
repeats it) over the box :data:`BOUNDS` in the logarithm of the fitted parameters, then
Nelder-Mead from the best design point. The two settings modes of a point run in ``--workers``
processes; costs are cached, so Nelder-Mead never re-simulates a point. The best point and the
stored FITTED are then costed on ``--holdout`` fresh seeds (200, 201, ...); ``--write`` stores the
best in the FITTED block of ``backend/forceskill/robot/phantom.py`` only if it costs less there
(with ``--holdout 0``, always).
"""

from __future__ import annotations

import argparse
import json
import re
import time
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize
from scipy.stats import qmc

from forceskill.analysis.experts import NEAREST
from forceskill.robot.phantom import FITTED, PhantomParameters
from forceskill.services.assessment.fitting import shipped_reference
from forceskill.services.robot import phantom_report
from forceskill.services.robot.objectives import SETTINGS_MODES

BOUNDS = {
    "cutting_gain": (0.5, 3.0),
    "slice_gain": (0.1, 2.0),
    "indentation_gain": (0.3, 4.0),
    "retension_rate_hz": (0.02, 0.8),
    "depth_exponent": (0.2, 1.2),
}
"""Search box of the fitted parameters (log-uniform): force level, Atkins slicing, edge loading
by the vertical speed, re-tensioning rate, and how the engaged edge grows with depth (1: a
straight edge, 0.5: a round belly whose chord grows as the square root of the depth)."""
NAMES = tuple(BOUNDS)
START = {
    "cutting_gain": 1.568,
    "slice_gain": 0.875,
    "indentation_gain": 2.256,
    "retension_rate_hz": 0.4237,
    "depth_exponent": 0.8049,
}
"""First design point, fixed so that a rerun repeats the same search: the best of a global run
with onset-aligned profiles (``--seeds 12 --sobol 40 --evaluations 90``, 128 evaluations, cost
0.81) that started from the fit before the alignment (cutting gain 1.757, slice gain 0.7228,
indentation gain 1.993, re-tensioning 0.2338 Hz, gamma 0.9115)."""
FIT_FIRST_SEED = 100
HOLDOUT_FIRST_SEED = 200
FIT_RHOS = tuple(float(r) for r in range(1, 8))
CHECK_PENALTY = 0.25
HINGE_R = 0.15
HINGE_WEIGHT = 4.0
SOFT_NN_SCALE = 0.05
"""Squared-distance scale of the soft nearest neighbour (standardised units squared)."""
SOFT_ARGMAX_SHARPNESS = 4.0
"""Inverse temperature of the soft arg-max over rho (per score point)."""
TARGET_RHO = {"A": 6.0}
HIGH_RHO_TARGET = 4.5
MIN_GAIN = 0.5
PHANTOM_SOURCE = Path(__file__).resolve().parents[1] / "backend/forceskill/robot/phantom.py"


def r_cost(report: dict) -> float:
    """Distance of one mode's r values from the thesis' (Amplitude's target is r = 0)."""
    cost = 0.0
    for name, target in phantom_report.THESIS_CORRELATIONS.items():
        miss = abs(report["features"][name]["r"] - (target if target is not None else 0.0))
        cost += miss**2 + HINGE_WEIGHT * max(0.0, miss - HINGE_R) ** 2
    return cost


def soft_scores(
    points: np.ndarray, scores: np.ndarray, path: np.ndarray, scale: float = SOFT_NN_SCALE
) -> np.ndarray:
    """Soft 1-NN scores of the path's (Amplitude, Consistency) points, shape (len(path),).

    Reference trials are weighted by ``exp(-squared distance / scale)`` relative to the
    nearest; as ``scale`` goes to 0 this is the 1-NN score.
    """
    distance = ((path[:, None, :] - points[None, :, :]) ** 2).sum(axis=-1)
    weights = np.exp(-(distance - distance.min(axis=1, keepdims=True)) / scale)
    return (weights * scores[None, :]).sum(axis=1) / weights.sum(axis=1)


def optimum_cost(measurements: phantom_report.Measurements, reference: Any) -> float:
    """Smooth stand-in of the expert optimum checks on the seed-averaged coordinates."""
    rhos = np.array(measurements.rhos)
    means = [measurements.mean(i) for i in range(len(rhos))]
    path = np.array([[m["amplitude"], m["consistency"]] for m in means])
    cost = 0.0
    for expert, predictors in reference.predictors.items():
        nearest = next((p for p in predictors if p.method == NEAREST), None)
        if nearest is None or tuple(nearest.space) != ("amplitude", "consistency"):
            continue
        values = soft_scores(np.array(nearest.points), np.array(nearest.scores), path)
        weights = np.exp(SOFT_ARGMAX_SHARPNESS * (values - values.max()))
        best_rho = float((weights * rhos).sum() / weights.sum())
        span = rhos[-1] - rhos[0]
        if expert in TARGET_RHO:
            cost += ((best_rho - TARGET_RHO[expert]) / span) ** 2
        else:
            cost += (max(0.0, HIGH_RHO_TARGET - best_rho) / span) ** 2
        cost += max(0.0, MIN_GAIN - (values.max() - values[0])) ** 2
    return cost


def mode_cost(measurements: phantom_report.Measurements, reference: Any) -> tuple[float, dict]:
    """Cost of one settings mode and the report's findings it came from (without the seed
    bootstrap, which the cost does not use)."""
    report = phantom_report.findings(measurements, reference)
    failed = [k for k, ok in report["checks"].items() if k.startswith("expert_") and not ok]
    cost = r_cost(report) + optimum_cost(measurements, reference) + CHECK_PENALTY * len(failed)
    return cost, report


def _measure(task: tuple[dict[str, float], str, tuple[int, ...]]) -> phantom_report.Measurements:
    """Worker: one settings mode's measurements for one parameter set."""
    values, mode, seeds = task
    return phantom_report.measure(
        shipped_reference(), FIT_RHOS, seeds, mode, PhantomParameters(**values)
    )


class Fit:
    """Cached, parallel cost evaluations and their history."""

    def __init__(self, seeds: tuple[int, ...], workers: int) -> None:
        self.seeds = seeds
        self.reference = shipped_reference()
        self.pool = get_context("fork").Pool(workers) if workers > 1 else None
        self.cache: dict[tuple[float, ...], tuple[float, dict]] = {}
        self.history: list[tuple[float, dict[str, float], dict]] = []

    def evaluate(self, values: dict[str, float]) -> float:
        """Cost of one parameter set (cached; its two modes simulated in parallel)."""
        key = tuple(round(values[n], 6) for n in NAMES)
        if key not in self.cache:
            tasks = [(values, mode, self.seeds) for mode in SETTINGS_MODES]
            measured = (self.pool.map if self.pool else map)(_measure, tasks)
            reports, total = {}, 0.0
            for mode, measurements in zip(SETTINGS_MODES, measured, strict=True):
                cost, reports[mode] = mode_cost(measurements, self.reference)
                total += cost
            self.cache[key] = (total, reports)
            self.history.append((total, values, reports))
            shown = ", ".join(f"{k} {v:.3g}" for k, v in values.items())
            print(f"#{len(self.history):>3} cost {total:.4f} ({shown})", flush=True)
            print(summary(reports), flush=True)
        return self.cache[key][0]

    def close(self) -> None:
        if self.pool:
            self.pool.close()
            self.pool.join()


def summary(reports: dict) -> str:
    """One line per mode: r per feature, the experts' optima and the failed checks."""
    return "\n".join(
        f"    {mode:<10} {phantom_report.findings_line(report)}" for mode, report in reports.items()
    )


def values_of(x: np.ndarray) -> dict[str, float]:
    """Parameter values of a point in log space."""
    return dict(zip(NAMES, np.exp(x).tolist(), strict=True))


def write_fitted(values: dict[str, float]) -> None:
    """Replace the FITTED block of phantom.py with ``values`` (4 significant digits)."""
    body = "".join(f'    "{name}": {values[name]:.4g},\n' for name in NAMES)
    block = f"# BEGIN FITTED\nFITTED: dict[str, float] = {{\n{body}}}\n# END FITTED"
    text = PHANTOM_SOURCE.read_text(encoding="utf-8")
    updated, count = re.subn(r"# BEGIN FITTED\n.*?# END FITTED", block, text, flags=re.S)
    if count != 1:
        raise SystemExit(f"no FITTED block found in {PHANTOM_SOURCE}")
    PHANTOM_SOURCE.write_text(updated, encoding="utf-8")
    print(f"wrote the fitted parameters to {PHANTOM_SOURCE}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sobol", type=int, default=0, help="Sobol design points (0: none)")
    parser.add_argument("--evaluations", type=int, default=60, help="Nelder-Mead budget")
    parser.add_argument("--seeds", type=int, default=20, help="phantom seeds per rho (2-100)")
    parser.add_argument(
        "--from", dest="origin", choices=("start", "fitted"), default="start",
        help="first design point: START, or the stored FITTED values",
    )  # fmt: skip
    parser.add_argument("--workers", type=int, default=2, help="simulation processes")
    parser.add_argument(
        "--holdout", type=int, default=80, help="fresh seeds judging the result (0: none)"
    )
    parser.add_argument(
        "--write", action="store_true", help="store the result in phantom.py if it judges better"
    )
    args = parser.parse_args()
    if not 2 <= args.seeds <= HOLDOUT_FIRST_SEED - FIT_FIRST_SEED or args.holdout < 0:
        parser.error("--seeds must be 2-100 (the fit's seeds end before the fresh ones), "
                     "--holdout at least 0")  # fmt: skip
    started = time.perf_counter()
    fit = Fit(tuple(FIT_FIRST_SEED + i for i in range(args.seeds)), args.workers)
    low = np.log([BOUNDS[n][0] for n in NAMES])
    high = np.log([BOUNDS[n][1] for n in NAMES])
    origin = START if args.origin == "start" else FITTED
    design = [np.log([origin[n] for n in NAMES])]
    if args.sobol:
        unit = qmc.Sobol(len(NAMES), scramble=True, seed=0).random(args.sobol)
        design += list(qmc.scale(unit, low, high))
    costs = [fit.evaluate(values_of(np.clip(x, low, high))) for x in design]
    x0 = np.clip(design[int(np.argmin(costs))], low, high)
    print(f"\nNelder-Mead from design point cost {min(costs):.4f}", flush=True)
    step = 0.15 * (high - low)
    simplex = np.array([x0] + [np.clip(x0 + step * e, low, high) for e in np.eye(len(NAMES))])
    minimize(
        lambda x: fit.evaluate(values_of(np.clip(x, low, high))),
        x0,
        method="Nelder-Mead",
        options={"maxfev": args.evaluations, "initial_simplex": simplex, "xatol": 0.01},
    )
    fit.close()
    best_cost, best, reports = min(fit.history, key=lambda h: h[0])
    print(f"\nbest of {len(fit.history)} evaluations: cost {best_cost:.4f}")
    print(json.dumps({k: float(f"{v:.4g}") for k, v in best.items()}, indent=2))
    print(summary(reports))
    print(f"fit took {time.perf_counter() - started:.0f} s")
    better = judge(best, args.holdout, args.workers) if args.holdout else True
    if args.write and better:
        write_fitted(best)
    elif args.write:
        print("not written: the fit's best is not better than FITTED on the fresh seeds")


def judge(best: dict[str, float], count: int, workers: int) -> bool:
    """Whether ``best`` has a lower cost than the stored :data:`FITTED` it would replace, on
    ``count`` fresh seeds (200, 201, ...: seen by neither the fit nor the report)."""
    seeds = tuple(HOLDOUT_FIRST_SEED + i for i in range(count))
    print(f"\njudged on seeds {seeds[0]}-{seeds[-1]}:")
    fit = Fit(seeds, workers)
    stored, found = fit.evaluate(dict(FITTED)), fit.evaluate(best)
    fit.close()
    print(f"FITTED cost {stored:.4f}, best cost {found:.4f}")
    return bool(found < stored)


if __name__ == "__main__":
    main()
