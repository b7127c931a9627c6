"""Fit the SIMULATED phantom's free parameters to the thesis' chapter 6 numbers.

Run: ``python3 scripts/fit_phantom.py [--evaluations 40] [--seeds 3] [--write]``.

Targets (thesis 6.4, Figs. 6.4-6.6, measured on the real robot): Pearson r of rho against
Smoothness +0.74, Consistency +0.82, Confidence +0.78, Energy +0.58 and Amplitude ~ 0 (not
significant); every expert's 1-NN predicted score best at higher rho, expert A's near rho = 6.

Each cost evaluation runs the full pipeline (sawing generator -> SIMULATED robot and phantom ->
force -> HMM fit -> features on the shipped reference) on rho = 1, 2, ..., 7 with ``--seeds``
phantom seeds (100, 101, ...: disjoint from the report's seeds 0, 1, ..., so the report is an
out-of-sample check) in BOTH settings modes (thesis and forceskill generators), and sums
``sum_f (r_f - r*_f)^2 + r_amplitude^2 + 0.25 * (failed optimum checks)`` over the two modes.
Nelder-Mead on the logarithm of the four fitted parameters (cutting_gain, slice_gain,
indentation_gain, retension_rate_hz) from the documented start below; the other phantom
parameters stay at their physical values. ``--write`` stores the result in the FITTED block of
``backend/forceskill/robot/phantom.py``.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from forceskill.robot.phantom import FITTED, PhantomParameters
from forceskill.services.assessment.fitting import shipped_reference
from forceskill.services.robot import phantom_report
from forceskill.services.robot.objectives import SETTINGS_MODES

NAMES = ("cutting_gain", "slice_gain", "indentation_gain", "retension_rate_hz")
START = {"cutting_gain": 2.0, "slice_gain": 0.5, "indentation_gain": 1.5, "retension_rate_hz": 0.2}
"""Start of the search: force level near the cohort's, mild slicing, an edge loaded by the
vertical speed, the previous phantom's re-tensioning rate."""
FIT_RHOS = tuple(float(r) for r in range(1, 8))
CHECK_PENALTY = 0.25
PHANTOM_SOURCE = Path(__file__).resolve().parents[1] / "backend/forceskill/robot/phantom.py"


def mode_cost(report: dict) -> float:
    """Squared distance of one mode's r values from the thesis', plus failed optimum checks."""
    features = report["features"]
    cost = sum(
        (features[name]["r"] - (target if target is not None else 0.0)) ** 2
        for name, target in phantom_report.THESIS_CORRELATIONS.items()
    )
    failed = [k for k, ok in report["checks"].items() if k.startswith("expert_") and not ok]
    return cost + CHECK_PENALTY * len(failed)


def evaluate(values: dict[str, float], reference, seeds: tuple[int, ...]) -> tuple[float, dict]:
    """Cost of phantom parameters ``values`` and the per-mode reports it came from."""
    parameters = PhantomParameters(**values)
    reports = {}
    for mode in SETTINGS_MODES:
        measured = phantom_report.measure(reference, FIT_RHOS, seeds, mode, parameters)
        reports[mode] = phantom_report.report_of(measured, reference)
    return sum(mode_cost(r) for r in reports.values()), reports


def summary(reports: dict) -> str:
    """One line per mode: r per feature and the failed checks."""
    lines = []
    for mode, report in reports.items():
        rs = " ".join(f"{n[:5]} {f['r']:+.2f}" for n, f in report["features"].items())
        failed = [k for k, ok in report["checks"].items() if not ok]
        lines.append(f"    {mode:<10} {rs}; failed: {', '.join(failed) or 'none'}")
    return "\n".join(lines)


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
    parser.add_argument("--evaluations", type=int, default=40, help="Nelder-Mead budget")
    parser.add_argument("--seeds", type=int, default=3, help="phantom seeds per rho")
    parser.add_argument("--from-fitted", action="store_true", help="start at the stored fit")
    parser.add_argument("--write", action="store_true", help="store the result in phantom.py")
    args = parser.parse_args()
    started = time.perf_counter()
    reference = shipped_reference()
    seeds = tuple(100 + i for i in range(args.seeds))
    start = FITTED if args.from_fitted else START
    x0 = np.log([start[name] for name in NAMES])
    history: list[tuple[float, dict[str, float], dict]] = []

    def cost(x: np.ndarray) -> float:
        values = dict(zip(NAMES, np.exp(x).tolist(), strict=True))
        value, reports = evaluate(values, reference, seeds)
        history.append((value, values, reports))
        shown = ", ".join(f"{k} {v:.3g}" for k, v in values.items())
        print(f"#{len(history):>3} cost {value:.4f} ({shown})\n{summary(reports)}", flush=True)
        return value

    simplex = np.array([x0] + [x0 + np.log(1.6) * np.eye(len(NAMES))[i] for i in range(len(NAMES))])
    minimize(
        cost,
        x0,
        method="Nelder-Mead",
        options={"maxfev": args.evaluations, "initial_simplex": simplex, "xatol": 0.02},
    )
    best_cost, best, reports = min(history, key=lambda h: h[0])
    print(f"\nbest of {len(history)} evaluations: cost {best_cost:.4f}")
    print(json.dumps({k: float(f"{v:.4g}") for k, v in best.items()}, indent=2))
    print(summary(reports))
    print(f"fit took {time.perf_counter() - started:.0f} s")
    if args.write:
        write_fitted(best)


if __name__ == "__main__":
    main()
