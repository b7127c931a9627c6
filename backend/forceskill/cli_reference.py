"""`forceskill reference build | report`: a reference model from a cohort directory, and its
honest record (nested leave-one-out against the constant baseline, interval coverage)."""

from __future__ import annotations

import argparse
import json
import sys
import time


def _progress(message: str) -> None:
    print(f"\r{message}   ", end="", file=sys.stderr, flush=True)


def cmd_reference_build(args: argparse.Namespace) -> int:
    """Fit every trial of DIR, learn and assess the reference, write REF.json."""
    from forceskill.analysis import pipeline
    from forceskill.services.assessment.reference_files import read_cohort, write_model
    from forceskill.services.errors import InvalidInput

    started = time.perf_counter()
    try:
        cohort = read_cohort(args.directory)
        print(
            f"{len(cohort.trials)} trials, experts {', '.join(cohort.experts) or 'none'}",
            file=sys.stderr,
        )
        model = pipeline.build_reference(cohort.trials, progress=_progress)
        write_model(model, args.out)
    except (InvalidInput, ValueError, OSError) as exc:
        print(f"\nreference build: {getattr(exc, 'message', exc)}", file=sys.stderr)
        return 1
    seconds = time.perf_counter() - started
    print(f"\nwrote {args.out} ({model.version}) in {seconds:.1f} s", file=sys.stderr)
    return 0


def cmd_reference_report(args: argparse.Namespace) -> int:
    """Re-learn REF.json's reference from its stored fits and print the nested-LOO record."""
    from forceskill.analysis import pipeline
    from forceskill.services.assessment.reference_files import read_model
    from forceskill.services.errors import InvalidInput

    try:
        stored = read_model(args.model)
        model = pipeline.reference_from_parameters(
            stored.labels,
            stored.roles,
            stored.parameters,
            stored.scores,
            stored.fit_settings,
            progress=lambda done, total: _progress(f"leave-one-out fold {done}/{total}"),
        )
    except (InvalidInput, ValueError) as exc:
        print(f"reference report: {getattr(exc, 'message', exc)}", file=sys.stderr)
        return 1
    print(file=sys.stderr)
    report = model.assessment.report()
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False))
        return 0
    for target, record in report["experts"].items():
        rho = "n/a" if record["spearman"] is None else f"{record['spearman']:+.2f}"
        verdict = "beats" if record["beats_baseline"] else "does NOT beat"
        print(
            f"{target:>9}: {record['predictor']}: LOO MAE {record['loo_mae']:.3f} {verdict} "
            f"the average ({record['baseline_mae']:.3f}); Spearman {rho}; "
            f"{100 * model.assessment.level:.0f} % interval covers "
            f"{100 * record['interval_coverage']:.0f} %"
        )
    return 0


def add_reference_commands(commands: argparse._SubParsersAction) -> None:
    """Register `reference build` and `reference report` on the top-level command parser."""
    reference = commands.add_parser("reference", help="build and assess reference models")
    actions = reference.add_subparsers(dest="reference_command", required=True)
    build = actions.add_parser("build", help="fit a cohort directory into a reference model")
    build.add_argument("directory", help="folder with forces.csv and trials.csv")
    build.add_argument("--out", required=True, help="REF.json to write")
    build.set_defaults(func=cmd_reference_build)
    report = actions.add_parser("report", help="nested leave-one-out record of a reference")
    report.add_argument("model", help="REF.json written by `forceskill reference build`")
    report.add_argument("--json", action="store_true", help="print JSON")
    report.set_defaults(func=cmd_reference_report)
