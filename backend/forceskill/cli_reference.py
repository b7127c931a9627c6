"""`forceskill reference build | report`: a reference model from a cohort directory, and its
honest record (nested leave-one-out against the constant baseline, interval coverage);
`reference versions | activate`: the site database's stored versions, listed and activated."""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import TYPE_CHECKING, Any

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
    build.add_argument("directory", help="folder with forces.csv and trials.csv")
    build.add_argument("--out", required=True, help="REF.json to write")
    build.set_defaults(func=cmd_reference_build)
    report = actions.add_parser("report", help="nested leave-one-out record of a reference")
    report.add_argument("model", help="REF.json written by `forceskill reference build`")
    report.add_argument("--json", action="store_true", help="print JSON")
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
