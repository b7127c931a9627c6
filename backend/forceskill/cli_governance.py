"""`forceskill erase CODE --confirm CODE --as ADMIN`: the erasure of docs/governance.md
from the command line, through the same audited service as the API."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict

from forceskill.cli_options import add_database, settings_from
from forceskill.cli_reference import AS_HELP, _admin, _session_factory


def cmd_erase_subject(args: argparse.Namespace) -> int:
    """Erase the subject with code CODE (refused unless --confirm repeats it); print the counts."""
    from sqlalchemy import select

    from forceskill.services.errors import DomainError
    from forceskill.services.governance.erasure import erase_subject
    from forceskill.services.media.store import store_for
    from forceskill.storage.engine import transaction
    from forceskill.storage.models import Subject

    store = store_for(settings_from(args))
    try:
        with transaction(_session_factory(args)) as session:
            principal = _admin(session, args.actor)
            subject_id = session.scalar(select(Subject.id).where(Subject.code == args.code))
            if subject_id is None:
                print(f"erase: no subject has the code {args.code!r}", file=sys.stderr)
                return 1
            erased = erase_subject(session, principal, store, subject_id, confirm=args.confirm)
    except DomainError as exc:
        print(f"erase: {exc.message}", file=sys.stderr)
        return 1
    print(json.dumps(asdict(erased)))
    return 0


def add_governance_commands(commands: argparse._SubParsersAction) -> None:
    """Register `erase` on the command parser."""
    erase = commands.add_parser("erase", help="erase a subject everywhere (docs/governance.md)")
    erase.add_argument("code", help="the subject's code")
    erase.add_argument("--confirm", required=True, metavar="CODE", help="the code, repeated")
    erase.add_argument("--as", dest="actor", required=True, metavar="EMAIL", help=AS_HELP)
    add_database(erase)
    erase.set_defaults(func=cmd_erase_subject)
