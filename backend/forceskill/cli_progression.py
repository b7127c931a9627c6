"""`forceskill progression OUTCOMES.csv`: a Bernoulli CUSUM or LC-CUSUM of a researcher's own
outcomes, at a given limit or one chosen for a stated false-signal probability over a horizon."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from forceskill.analysis.cusum import MAX_HORIZON

METHODS = {"cusum": False, "lc-cusum": True}
"""Method name -> ``learning`` (the LC-CUSUM turns the hypotheses round)."""


def _rate(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and 0.0 < value < 1.0):
        raise argparse.ArgumentTypeError(f"a failure rate between 0 and 1, not {text}")
    return value


def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"a positive number, not {text}")
    return value


def _horizon(text: str) -> int:
    value = int(text)
    if not 1 <= value <= MAX_HORIZON:
        raise argparse.ArgumentTypeError(f"1 to {MAX_HORIZON} trials, not {text}")
    return value


def add_progression_command(commands: argparse._SubParsersAction) -> None:
    """Register `progression` on the top-level sub-commands."""
    parser = commands.add_parser(
        "progression", help="CUSUM or LC-CUSUM of OUTCOMES.csv (1 failure, 0 success)"
    )
    parser.add_argument("outcomes", type=Path, help="CSV with a column 'outcome', in trial order")
    parser.add_argument("--method", choices=sorted(METHODS), required=True)
    parser.add_argument("--acceptable", type=_rate, required=True, help="failure rate p0")
    parser.add_argument("--unacceptable", type=_rate, required=True, help="failure rate p1 > p0")
    limit = parser.add_mutually_exclusive_group(required=True)
    limit.add_argument("--limit", type=_positive, help="the limit h the score signals at")
    limit.add_argument(
        "--alpha", type=_positive, help="choose h: false-signal probability within --horizon"
    )
    parser.add_argument("--horizon", type=_horizon, help="trials the --alpha holds over")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.set_defaults(func=cmd_progression)


def cmd_progression(args: argparse.Namespace) -> int:
    """Read the outcomes, choose or take the limit, print the chart."""
    from forceskill.analysis.cusum import CusumError, bernoulli_cusum, bernoulli_limit
    from forceskill.services.errors import InvalidInput
    from forceskill.services.progression.outcomes_file import read_outcomes

    learning = METHODS[args.method]
    try:
        if args.alpha is not None and args.horizon is None:
            raise CusumError("--alpha needs --horizon: the trials the probability holds over")
        if args.limit is not None and args.horizon is not None:
            raise CusumError("--horizon goes with --alpha, not with --limit")
        outcomes = read_outcomes(args.outcomes)
        choice = None
        if args.alpha is not None:
            choice = bernoulli_limit(
                args.acceptable, args.unacceptable, args.alpha, args.horizon, learning=learning
            )
        limit = choice.limit if choice is not None else args.limit
        chart = bernoulli_cusum(
            outcomes, args.acceptable, args.unacceptable, limit, learning=learning
        )
    except (CusumError, InvalidInput) as exc:
        print(f"progression: {getattr(exc, 'message', exc)}", file=sys.stderr)
        return 1
    result: dict[str, Any] = {
        "method": args.method,
        "acceptable": args.acceptable,
        "unacceptable": args.unacceptable,
        "n_outcomes": len(outcomes),
        "score": [round(float(v), 6) for v in chart.score],
        "limit": chart.limit,
        "signal": chart.signal,
    }
    if choice is not None:
        result["limit_choice"] = {
            "alpha": choice.alpha,
            "horizon": choice.horizon,
            "false_signal_probability": choice.false_signal_probability,
            "method": choice.method,
        }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    meaning = "competence" if learning else "deterioration"
    said = f"signals {meaning} at trial {chart.signal}" if chart.signal else "no signal"
    print(f"{args.method}: {len(outcomes)} outcomes, limit {chart.limit:.4g}: {said}")
    if choice is not None:
        held = choice.false_signal_probability
        print(
            f"  limit chosen for a false-signal probability of {held:.4f} (at most "
            f"{choice.alpha}) within {choice.horizon} trials, {choice.method}"
        )
    return 0
