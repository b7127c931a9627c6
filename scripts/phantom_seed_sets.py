"""How far the SIMULATED phantom's report moves between seed sets, and why thesis settings move
little (docs/reproduction.md, chapter 6).

Run: ``python3 scripts/phantom_seed_sets.py [--sets 4] [--size 20] [--workers 2]``. Prints:

* per settings mode and disjoint seed set (0-19, 20-39, ... by default) each feature's r against
  rho on the fit's grid (rho = 1, 2, ..., 7), the experts' optima and the failed checks. The
  report (``forceskill robot phantom-report``) uses seeds 0, 1, ..., the fit
  (``scripts/fit_phantom.py``) 100 and up, so the sets past the report's are fresh draws;
* per settings mode the sawing generator's z_b at rho = 1, 4, 7, 10 (its spread, speed and the
  AR(2) coefficients; 200 draws), and the seed-averaged (Amplitude, Consistency) path of the
  first seed set at rho = 1, 4, 7, on which the experts' 1-NN scores are read.
"""

from __future__ import annotations

import argparse
from multiprocessing import get_context

import numpy as np

from forceskill.robot.sawing import elliptical_arc
from forceskill.services.assessment.fitting import shipped_reference
from forceskill.services.robot import phantom_report
from forceskill.services.robot.objectives import SETTINGS_MODES, sawing_model

RHOS = phantom_report.rho_grid(7)
SPREAD_RHOS = (1.0, 4.0, 7.0, 10.0)
PATH_RHOS = (1.0, 4.0, 7.0)  # points of RHOS: the path is read off the seed sets measured
DRAWS = 200


def seed_set_lines(task: tuple[str, tuple[int, ...]]) -> tuple[str, str]:
    """Worker: the findings of one mode and seed set on one line, and its path line."""
    mode, seeds = task
    reference = shipped_reference()
    measurements = phantom_report.measure(reference, RHOS, seeds, mode)
    found = phantom_report.findings(measurements, reference)
    line = f"{mode:<10} seeds {seeds[0]:>3}-{seeds[-1]:<3} {phantom_report.findings_line(found)}"
    return line, path_line(measurements)


def spread_line(mode: str) -> str:
    """The generator's z_b per rho: mean standard deviation (mm), RMS speed (mm/s), a1, a2."""
    model, t = sawing_model(mode), elliptical_arc("upper").t
    parts = []
    for rho in SPREAD_RHOS:
        draws = [model.sample_behaviour(rho, t, seed) for seed in range(DRAWS)]
        spread = np.mean([np.std(z) for z in draws])
        speed = np.mean([np.sqrt(np.mean(np.gradient(z, t) ** 2)) for z in draws])
        code = model.behaviour_parameters(rho)
        ar2 = f"a1 {code.a1:+.2f} a2 {code.a2:+.2f}"
        parts.append(f"rho {rho:g}: sd {spread:.2f} mm, {speed:.1f} mm/s, {ar2}")
    return f"{mode:<10} z_b " + "; ".join(parts)


def path_line(measurements: phantom_report.Measurements) -> str:
    """Seed-averaged (Amplitude, Consistency) at :data:`PATH_RHOS` (standardised units)."""
    points = [measurements.mean(measurements.rhos.index(rho)) for rho in PATH_RHOS]
    shown = ", ".join(
        f"rho {rho:g} ({p['amplitude']:+.2f}, {p['consistency']:+.2f})"
        for rho, p in zip(PATH_RHOS, points, strict=True)
    )
    seeds = measurements.seeds
    return (
        f"{measurements.settings_mode:<10} path (Amplitude, Consistency), "
        f"seeds {seeds[0]}-{seeds[-1]}: {shown}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=4, help="disjoint seed sets")
    parser.add_argument("--size", type=int, default=20, help="phantom seeds per set")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    if args.sets < 1 or args.size < 2 or args.workers < 1:
        parser.error("--sets and --workers must be at least 1, --size at least 2")
    tasks = [
        (mode, tuple(range(start, start + args.size)))
        for start in range(0, args.sets * args.size, args.size)
        for mode in SETTINGS_MODES
    ]
    paths = {}  # per mode, the path of its first seed set
    with get_context("spawn").Pool(args.workers) as pool:
        for (mode, _), (line, path) in zip(tasks, pool.imap(seed_set_lines, tasks), strict=True):
            print(line, flush=True)
            paths.setdefault(mode, path)
    for mode in SETTINGS_MODES:
        print(spread_line(mode), flush=True)
        print(paths[mode], flush=True)


if __name__ == "__main__":
    main()
