"""The `forceskill` command: demo, serve, db, import, user (and the later issues' commands)."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

from forceskill.settings import Settings

log = logging.getLogger("forceskill")


def _settings(args: argparse.Namespace) -> Settings:
    """Environment settings with the command line's --database/--host/--port on top."""
    overrides = {
        key: value
        for key, value in (
            ("database_url", getattr(args, "database", None)),
            ("host", getattr(args, "host", None)),
            ("port", getattr(args, "port", None)),
        )
        if value is not None
    }
    return Settings(**overrides)


def _database_url(value: str) -> str:
    """Accept a URL or a plain SQLite file path for --database."""
    return value if "://" in value else f"sqlite:///{value}"


def _prepare(settings: Settings) -> None:
    from forceskill.storage.migrate import upgrade

    upgrade(settings.database_url)


def _serve(settings: Settings) -> None:
    import uvicorn

    from forceskill.api.app import create_app

    app = create_app(settings)
    print(f"forceskill is serving on http://{settings.host}:{settings.port}", flush=True)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="info")


def cmd_demo(args: argparse.Namespace) -> int:
    """Migrate, import the reference cohort, create the demo accounts, then serve."""
    from forceskill.services.demo import ensure_demo
    from forceskill.storage.engine import make_engine, make_session_factory, transaction

    settings = _settings(args)
    _prepare(settings)
    with transaction(make_session_factory(make_engine(settings.database_url))) as session:
        setup = ensure_demo(session, settings.reference_force_n)
    print(f"database: {settings.database_url}")
    if setup.trials_added:
        print(f"imported {setup.trials_added} reference trials")
    if setup.new_passwords:
        print("demo accounts (passwords are shown this once):")
        for email, password in setup.new_passwords.items():
            print(f"  {email:32s} {password}")
    else:
        print("demo accounts exist already; reset a password with `forceskill user password EMAIL`")
    _serve(settings)
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    settings = _settings(args)
    if settings.database_url.startswith("sqlite"):
        _prepare(settings)
    _serve(settings)
    return 0


def cmd_db(args: argparse.Namespace) -> int:
    from forceskill.storage.migrate import current, upgrade

    settings = _settings(args)
    if args.action == "upgrade":
        upgrade(settings.database_url)
    print(f"database at revision {current(settings.database_url)}")
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    from forceskill.services.reference_cohort import import_reference
    from forceskill.storage.engine import make_engine, make_session_factory, transaction

    settings = _settings(args)
    _prepare(settings)
    with transaction(make_session_factory(make_engine(settings.database_url))) as session:
        summary = import_reference(session, None, settings.reference_force_n)
    print(f"reference cohort: {summary.trials_added} trials, {summary.ratings_added} ratings added")
    return 0


def cmd_user_password(args: argparse.Namespace) -> int:
    from sqlalchemy import select

    from forceskill.services.accounts import update_user
    from forceskill.services.security import new_password
    from forceskill.storage.engine import make_engine, make_session_factory, transaction
    from forceskill.storage.models import User

    settings = _settings(args)
    with transaction(make_session_factory(make_engine(settings.database_url))) as session:
        user = session.scalar(select(User).where(User.email == args.email.lower()))
        if user is None:
            print(f"no user with email {args.email}", file=sys.stderr)
            return 1
        password = new_password()
        update_user(session, user, user.id, password=password)
    print(f"new password for {args.email} (shown this once): {password}")
    return 0


def _add_database(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--database",
        type=_database_url,
        help="database URL or SQLite file (default: FORCESKILL_DATABASE_URL or ./forceskill.db)",
    )


def _add_server(parser: argparse.ArgumentParser) -> None:
    _add_database(parser)
    parser.add_argument("--host", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="port to listen on (default 8000)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="forceskill", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)

    demo = commands.add_parser("demo", help="set up the demo site and serve it")
    _add_server(demo)
    demo.set_defaults(func=cmd_demo)

    serve = commands.add_parser("serve", help="serve the dashboard and the REST API")
    _add_server(serve)
    serve.set_defaults(func=cmd_serve)

    db = commands.add_parser("db", help="database schema")
    db.add_argument("action", choices=["upgrade", "current"])
    _add_database(db)
    db.set_defaults(func=cmd_db)

    imp = commands.add_parser("import", help="import data")
    imp.add_argument("what", choices=["reference"], help="'reference': the built-in cohort")
    _add_database(imp)
    imp.set_defaults(func=cmd_import)

    user = commands.add_parser("user", help="accounts")
    user.add_argument("action", choices=["password"], help="'password': set a new random one")
    user.add_argument("email")
    _add_database(user)
    user.set_defaults(func=cmd_user_password)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)
    args = build_parser().parse_args(argv)
    func: Callable[[argparse.Namespace], int] = args.func
    return func(args)


if __name__ == "__main__":
    sys.exit(main())
