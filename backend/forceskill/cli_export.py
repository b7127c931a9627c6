"""`forceskill export research OUT`: the research data package of the site's consented subjects
(services/exports/research), as a new folder or a ``.zip``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from forceskill.cli_options import add_database, settings_from


def add_export_commands(commands: argparse._SubParsersAction) -> None:
    """Register `export research` on the top-level sub-commands."""
    export = commands.add_parser("export", help="exports of the site's data")
    kinds = export.add_subparsers(dest="export_command", required=True)
    research = kinds.add_parser(
        "research", help="a de-identified data package of the subjects with research consent"
    )
    research.add_argument(
        "out", type=Path, help="a new folder, or a .zip archive, to write (never overwritten)"
    )
    research.add_argument("--cohort", metavar="NAME", help="only this cohort (default: every one)")
    add_database(research)
    research.set_defaults(func=cmd_export_research)


def cmd_export_research(args: argparse.Namespace) -> int:
    """Write the package (every consented subject: the operator holds the database); exit 1
    with the reason when it cannot be written."""
    from forceskill.services.errors import DomainError
    from forceskill.services.exports import research
    from forceskill.storage.engine import make_engine, make_session_factory, read_transaction

    out: Path = args.out
    if out.exists():
        print(f"export research: {out} exists; name a new folder or .zip", file=sys.stderr)
        return 1
    engine = make_engine(settings_from(args).database_url)
    try:
        with read_transaction(make_session_factory(engine)) as session:
            selection = research.select_research(session, None, args.cohort)
            research.export_research(session, selection, out, progress=_progress)
    except (DomainError, OSError) as exc:
        print(f"\nexport research: {getattr(exc, 'message', exc)}", file=sys.stderr)
        return 1
    finally:
        engine.dispose()
    print(
        f"\nwrote {out}: {len(selection.subject_ids)} subjects, {len(selection.trial_ids)} trials",
        file=sys.stderr,
    )
    return 0


def _progress(message: str) -> None:
    print(f"\r{message}   ", end="", file=sys.stderr, flush=True)
