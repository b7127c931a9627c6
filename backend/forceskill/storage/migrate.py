"""Alembic migrations run from code, so an installed wheel migrates without an alembic.ini."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config

import forceskill
from forceskill.storage.engine import normalise_url


def migrations_dir() -> Path:
    """The Alembic folder: inside the wheel (``_migrations``) or at the checkout's top level."""
    package = Path(forceskill.__file__).resolve().parent
    for candidate in (package / "_migrations", package.parents[1] / "migrations"):
        if (candidate / "env.py").exists():
            return candidate
    raise FileNotFoundError("forceskill's migrations folder is missing from this installation")


def alembic_config(database_url: str) -> Config:
    """An Alembic config pointing at the migrations folder and the given database."""
    config = Config()
    config.set_main_option("script_location", str(migrations_dir()))
    config.set_main_option("sqlalchemy.url", normalise_url(database_url).replace("%", "%%"))
    return config


def upgrade(database_url: str, revision: str = "head") -> None:
    """Bring the database schema to `revision` (default: the newest)."""
    command.upgrade(alembic_config(database_url), revision)


def current(database_url: str) -> str | None:
    """The revision the database is at, or None for an empty database."""
    from alembic.runtime.migration import MigrationContext
    from sqlalchemy import create_engine

    engine = create_engine(normalise_url(database_url))
    with engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()
