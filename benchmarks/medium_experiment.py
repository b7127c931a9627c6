"""Open- against closed-loop cutting on the SIMULATED two-medium task (thesis chapter 3).

Collects open-loop torque traces on random boundaries, trains the logistic-regression medium
classifier (10-fold cross-validation), then cuts the same fresh random boundaries open loop
and with the correction law (3.2). Prints success rates with Wilson 95 % intervals for each
seed. The thesis reports 50 % (open) against 72 % (closed) on a real PR2; these numbers come
from a simulator, not from that robot.

    python3 benchmarks/medium_experiment.py [--boundaries 200] [--training 111] [--seeds 0 1 2]
"""

from __future__ import annotations

import argparse
import time

from forceskill.robot.medium import run_medium_experiment


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--boundaries", type=int, default=200)
    parser.add_argument("--training", type=int, default=111, help="open-loop training traces")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    args = parser.parse_args()
    for seed in args.seeds:
        started = time.perf_counter()
        result = run_medium_experiment(args.training, args.boundaries, random_state=seed)
        seconds = time.perf_counter() - started
        (tn, fp), (fn, tp) = result.validation_confusion.tolist()
        print(
            f"seed {seed}: open loop {result.open_loop_rate:6.1%} "
            f"[{result.open_loop_ci[0]:.1%}, {result.open_loop_ci[1]:.1%}]  "
            f"closed loop {result.closed_loop_rate:6.1%} "
            f"[{result.closed_loop_ci[0]:.1%}, {result.closed_loop_ci[1]:.1%}]  "
            f"(n = {result.n_boundaries}; only closed {result.only_closed_succeeded}, "
            f"only open {result.only_open_succeeded}, McNemar p = {result.paired_p_value:.1e}; "
            f"classifier C = {result.classifier_C:g}, CV misclassification "
            f"{(fp + fn) / (tn + fp + fn + tp):.0%}; {seconds:.1f} s)"
        )


if __name__ == "__main__":
    main()
