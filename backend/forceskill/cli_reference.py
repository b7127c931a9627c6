"""`forceskill reference build | report`: a reference model from a cohort directory, and its
honest record (nested leave-one-out against the constant baseline, interval coverage; the
evidence of :mod:`forceskill.analysis.evidence`);
`reference versions | activate`: the site database's stored versions, listed and activated."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from forceskill.analysis.evidence import (
    DEFAULT_PERMUTATIONS,
    DEFAULT_SEED,
    DEFAULT_UNIT,
    UNITS,
)
from forceskill.analysis.ratings_curve import DEFAULT_REPEATS as DEFAULT_CURVE_REPEATS
from forceskill.cli_options import add_database, settings_from

if TYPE_CHECKING:
    from sqlalchemy.orm import Session, sessionmaker

    from forceskill.services.accounts.access import Principal
    from forceskill.storage.models import ReferenceModel

AS_HELP = "an active admin account: the audit log names it as the actor"
MAX_ID = 2**63 - 1
"""Largest row id (a 64-bit integer column): a larger one is refused before the database."""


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
    """Re-learn REF.json's reference from its stored fits, print the nested-LOO record and the
    evidence (pre-specified predictor, permutation p with Holm, CV+ intervals, yardstick)."""
    from forceskill.analysis import evidence, pipeline, ratings_curve
    from forceskill.analysis.assessment import CONSENSUS
    from forceskill.analysis.evidence import score_targets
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
            subjects=stored.subjects,
        )
        found = evidence.assess(
            model.labels,
            np.array(model.parameters),
            model.scores,
            model.subjects,
            unit=args.unit,
            permutations=args.permutations,
            seed=args.seed,
            progress=lambda done, total: _progress(f"evidence: axes refit {done}/{total}"),
        )
        curve = ratings_curve.learning_curve(
            np.array(model.parameters),
            score_targets(model.scores)[CONSENSUS],
            repeats=args.curve_repeats,
            seed=args.seed,
        )
    except (InvalidInput, ValueError) as exc:
        print(f"\nreference report: {getattr(exc, 'message', exc)}", file=sys.stderr)
        return 1
    print(file=sys.stderr)
    report = model.assessment.report() | {
        "evidence": found.to_dict(),
        "yardstick": evidence.yardstick(model.scores),
        "learning_curve": [point.to_dict() for point in curve],
    }
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False))
        return 0
    print("Per-fold selection, trial-level nested leave-one-out (exploratory):")
    for target, record in report["experts"].items():
        rho = "n/a" if record["spearman"] is None else f"{record['spearman']:+.2f}"
        verdict = "beats" if record["beats_baseline"] else "does NOT beat"
        print(
            f"{target:>9}: {record['predictor']}: LOO MAE {record['loo_mae']:.3f} {verdict} "
            f"the average ({record['baseline_mae']:.3f}); Spearman {rho}; "
            f"{100 * model.assessment.level:.0f} % interval covers "
            f"{100 * record['interval_coverage']:.0f} %"
        )
    _print_evidence(report["evidence"], report["yardstick"])
    _print_curve(report["learning_curve"])
    return 0


def _print_curve(curve: list[dict[str, Any]]) -> None:
    """The consensus predictor's learning curve as text: one line per number of rated trials."""
    print("\nLearning curve (consensus, nested leave-one-out MAE over subsamples of rated trials):")
    for point in curve:
        print(
            f"{point['n']:>5} rated: MAE {point['mae_mean']:.3f} +- {point['mae_sd']:.3f} "
            f"(range {point['mae_min']:.3f}-{point['mae_max']:.3f}, {point['repeats']} "
            f"subsamples) vs the average's {point['baseline_mae_mean']:.3f}"
        )


def _print_evidence(found: dict[str, Any], yardstick: dict[str, Any]) -> None:
    """The evidence and the yardstick as text: one line per target, the verdict first."""
    spec = found["prespecified"]
    print(
        f"\nEvidence ({found['unit']}-level folds: {found['folds']}; pre-specified "
        f"{spec['family']}({', '.join(spec['features'])}); {found['permutations']} shuffles, "
        f"seed {found['seed']}; {found['family']}):"
    )
    for target, record in found["targets"].items():
        interval = record["interval"]
        verdict = "reliable" if record["reliable"] else record["statement"]
        print(
            f"{target:>9}: held-out MAE {record['held_out_mae']:.3f} vs the average's "
            f"{record['baseline_mae']:.3f}; p {record['permutation_p']:.4f}, Holm "
            f"{record['permutation_p_holm']:.4f}: {verdict}; {100 * interval['level']:.0f} % "
            f"{interval['method']} mean width {interval['mean_width']:.2f} (the constant's "
            f"{interval['constant_mean_width']:.2f}), covers {100 * interval['coverage']:.0f} %; "
            f"guarantee {interval['guarantee_note']}"
        )
    for target, reason in found["skipped"].items():
        print(f"{target:>9}: not assessed: {reason}")
    if yardstick["reason"] is not None:
        print(f"Yardstick: {yardstick['reason']}")
    for expert, rater in yardstick["raters"].items():
        kappa = "n/a" if rater["kappa"] is None else f"{rater['kappa']:+.2f}"
        print(
            f"Yardstick {expert}: against the other experts' mean MAE {rater['mae']:.3f}, "
            f"quadratic kappa {kappa} ({rater['n']} trials)"
        )


def _bounded(low: int, high: int) -> Callable[[str], int]:
    """An argparse type: a whole number from low to high."""

    def parse(value: str) -> int:
        number = int(value) if value.isdigit() else -1
        if not low <= number <= high:
            raise argparse.ArgumentTypeError(f"must be a whole number from {low} to {high}")
        return number

    return parse


def _row_id(value: str) -> int:
    """A version id, 1..MAX_ID."""
    ident = int(value) if value.isdigit() else 0
    if not 1 <= ident <= MAX_ID:
        raise argparse.ArgumentTypeError(f"must be a whole number from 1 to {MAX_ID}")
    return ident


def _session_factory(args: argparse.Namespace) -> sessionmaker[Session]:
    """Sessions on --database, else FORCESKILL_DATABASE_URL."""
    from forceskill.storage.engine import make_engine, make_session_factory

    return make_session_factory(make_engine(settings_from(args).database_url))


def _admin(session: Session, email: str) -> Principal:
    """The active admin account `--as` names, as an in-process principal with admin scopes."""
    from sqlalchemy import select

    from forceskill.services.accounts.access import ROLE_SCOPES, Principal
    from forceskill.services.errors import Forbidden
    from forceskill.storage.models import User, UserRole

    address = email.strip().lower()
    user = None if len(address) > 254 else session.scalar(select(User).where(User.email == address))
    if user is None or not user.is_active or user.role is not UserRole.ADMIN:
        raise Forbidden(f"{email} is not an active admin account")
    return Principal(user=user, scopes=ROLE_SCOPES[UserRole.ADMIN], via="session")


def _summary(row: ReferenceModel) -> dict[str, Any]:
    """What an operator needs to tell versions apart; trials from provenance, else the model."""
    trials = row.provenance.get("n_trials")
    return {
        "id": row.id,
        "name": row.name,
        "version": row.version,
        "source": row.provenance.get("source"),
        "n_trials": trials if trials is not None else len(row.data.get("labels", ())),
        "code_version": row.code_version,
        "created_at": row.created_at.isoformat(),
        "is_active": row.is_active,
    }


def _line(version: dict[str, Any]) -> str:
    short = version["version"].removeprefix("reference-")[:12]
    created = version["created_at"][:16].replace("T", " ")
    marker = "ACTIVE" if version["is_active"] else ""
    return (
        f"{version['id']:>4}  {version['name'][:40]:<40}  {short:<12}  "
        f"{version['n_trials']:>6}  {created:<16}  {marker}"
    ).rstrip()


def cmd_reference_versions(args: argparse.Namespace) -> int:
    """List the site database's stored versions, newest first, the active one marked."""
    from forceskill.services.assessment.reference_versions import list_versions
    from forceskill.services.errors import DomainError
    from forceskill.storage.engine import read_transaction

    try:
        with read_transaction(_session_factory(args)) as session:
            versions = [_summary(r) for r in list_versions(session, _admin(session, args.actor))]
    except DomainError as exc:
        print(f"reference versions: {exc.message}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(versions, indent=2))
        return 0
    print(f"{'id':>4}  {'name':<40}  {'version':<12}  {'trials':>6}  created (UTC)")
    for version in versions:
        print(_line(version))
    return 0


def cmd_reference_activate(args: argparse.Namespace) -> int:
    """Activate a stored version through the audited service, as the `--as` admin."""
    from forceskill.services.assessment.reference_versions import activate_version, get_version
    from forceskill.services.errors import DomainError
    from forceskill.storage.engine import transaction

    try:
        with transaction(_session_factory(args)) as session:
            principal = _admin(session, args.actor)
            already = get_version(session, principal, args.id).is_active
            active = _summary(activate_version(session, principal, args.id))
    except DomainError as exc:
        print(f"reference activate: {exc.message}", file=sys.stderr)
        return 1
    state = "was already active" if already else "is now active"
    print(f"{active['name']} (id {active['id']}, {active['version']}) {state}")
    return 0


def add_reference_commands(commands: argparse._SubParsersAction) -> None:
    """Register `reference build | report | versions | activate` on the command parser."""
    reference = commands.add_parser(
        "reference", help="reference models: build, assess, list, activate"
    )
    actions = reference.add_subparsers(dest="reference_command", required=True)
    build = actions.add_parser("build", help="fit a cohort directory into a reference model")
    build.add_argument(
        "directory", help="folder or .zip (a research export) with forces.csv and trials.csv"
    )
    build.add_argument("--out", required=True, help="REF.json to write")
    build.set_defaults(func=cmd_reference_build)
    report = actions.add_parser(
        "report", help="nested leave-one-out record and the evidence of a reference"
    )
    report.add_argument("model", help="REF.json written by `forceskill reference build`")
    report.add_argument("--json", action="store_true", help="print JSON")
    report.add_argument(
        "--unit",
        choices=UNITS,
        default=DEFAULT_UNIT,
        help="what the evidence leaves out together: a subject's trials (default) or one trial",
    )
    report.add_argument(
        "--permutations",
        type=_bounded(1000, 100_000),
        default=DEFAULT_PERMUTATIONS,
        help=f"shuffles of the scores (1000-100000, default {DEFAULT_PERMUTATIONS})",
    )
    report.add_argument(
        "--seed",
        type=_bounded(0, 2**32 - 1),
        default=DEFAULT_SEED,
        help=f"seed of the shuffles (default {DEFAULT_SEED})",
    )
    report.add_argument(
        "--curve-repeats",
        type=_bounded(2, 200),
        default=DEFAULT_CURVE_REPEATS,
        help=f"subsamples per size of the learning curve (2-200, default {DEFAULT_CURVE_REPEATS})",
    )
    report.set_defaults(func=cmd_reference_report)
    versions = actions.add_parser("versions", help="the site database's stored versions")
    versions.add_argument("--as", dest="actor", required=True, metavar="EMAIL", help=AS_HELP)
    versions.add_argument("--json", action="store_true", help="print JSON")
    add_database(versions)
    versions.set_defaults(func=cmd_reference_versions)
    activate = actions.add_parser("activate", help="make a stored version the active one")
    activate.add_argument("id", type=_row_id, help="version id (`forceskill reference versions`)")
    activate.add_argument("--as", dest="actor", required=True, metavar="EMAIL", help=AS_HELP)
    add_database(activate)
    activate.set_defaults(func=cmd_reference_activate)
