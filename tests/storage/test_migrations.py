"""The migrations build the models' schema from an empty database, on SQLite and PostgreSQL."""

from __future__ import annotations

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import inspect, text
from tests.conftest import new_database_url

from forceskill.storage.base import Base
from forceskill.storage.engine import make_engine
from forceskill.storage.migrate import alembic_config, current, upgrade


@pytest.mark.parametrize("kind", ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_empty_database_upgrades_to_head_matching_models(kind, tmp_path):
    url = new_database_url(kind, tmp_path)
    try:
        assert current(url) is None
        upgrade(url)
        assert current(url) == ScriptDirectory.from_config(alembic_config(url)).get_current_head()
        engine = make_engine(url)
        with engine.connect() as connection:
            context = MigrationContext.configure(connection, opts={"compare_type": True})
            assert compare_metadata(context, Base.metadata) == []
            tables = set(inspect(connection).get_table_names())
        assert {t.name for t in Base.metadata.sorted_tables} <= tables
        engine.dispose()
    finally:
        if kind == "postgres":
            from tests.conftest import _drop_postgres_database

            _drop_postgres_database(url)


def test_sqlite_runs_with_wal_foreign_keys_and_full_sync(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'pragmas.db'}")
    with engine.connect() as connection:
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert connection.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert connection.execute(text("PRAGMA busy_timeout")).scalar() == 15000
        assert connection.execute(text("PRAGMA synchronous")).scalar() == 2  # FULL
    engine.dispose()
