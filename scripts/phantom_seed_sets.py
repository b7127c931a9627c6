"""How far the SIMULATED phantom's report moves between disjoint sets of phantom seeds.

Run: ``python3 scripts/phantom_seed_sets.py [--sets 4] [--size 20] [--workers 2]``. Prints, per
settings mode and per seed set (0-19, 20-39, ... by default), each feature's r against rho on
the fit's grid (rho = 1, 2, ..., 7), the experts' optima and the report's failed checks. The
report (``forceskill robot phantom-report``) uses seeds 0, 1, ...; the fit
(``scripts/fit_phantom.py``) seeds 100 and up, so the sets here past the report's say what a
fresh draw of the same phantom gives.
"""

from __future__ import annotations

import argparse
from multiprocessing import get_context

from forceskill.services.assessment.fitting import shipped_reference
from forceskill.services.robot import phantom_report
from forceskill.services.robot.objectives import SETTINGS_MODES

RHOS = tuple(float(r) for r in range(1, 8))


def seed_set_line(task: tuple[str, tuple[int, ...]]) -> str:
    """Worker: one line of r, optima and failed checks for one mode and seed set."""
    mode, seeds = task
    reference = shipped_reference()
    measurements = phantom_report.measure(reference, RHOS, seeds, mode)
    correlation = phantom_report.correlations(measurements)
    optima = phantom_report.expert_optima(measurements, reference)
    failed = [name for name, ok in phantom_report.checks(correlation, optima).items() if not ok]
    rs = " ".join(f"{name[:5]} {value['r']:+.2f}" for name, value in correlation.items())
    best = " ".join(f"{expert} {value['optimum_rho']:.1f}" for expert, value in optima.items())
    return (
        f"{mode:<10} seeds {seeds[0]:>3}-{seeds[-1]:<3} {rs}; optima {best}; "
        f"failed: {', '.join(failed) or '-'}"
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
    with get_context("spawn").Pool(args.workers) as pool:
        for line in pool.imap(seed_set_line, tasks):
            print(line, flush=True)


if __name__ == "__main__":
    main()
