"""Command-line options shared by the `forceskill` commands: which database, and the settings
they give on top of the environment."""

from __future__ import annotations

import argparse

from forceskill.settings import Settings


def settings_from(args: argparse.Namespace) -> Settings:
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


def add_database(parser: argparse.ArgumentParser) -> None:
    """The --database option (a URL or an SQLite file)."""
    parser.add_argument(
        "--database",
        type=_database_url,
        help="database URL or SQLite file (default: FORCESKILL_DATABASE_URL or ./forceskill.db)",
    )
