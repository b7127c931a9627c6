"""Fixtures of the ingest service tests: a real SQLite file migrated to head, and the test
world in it (ingest threads open sessions of their own, so these tests cannot use the suite's
shared, rolled-back session and its ``world``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy.orm import Session, sessionmaker
from tests import factories
from tests.databases import new_migrated_sqlite

from forceskill.storage.engine import make_engine, make_session_factory


@pytest.fixture
def db(tmp_path: Path) -> Iterator[sessionmaker[Session]]:
    """Sessions on a fresh SQLite file (``ingest.db`` in the test's folder)."""
    url = f"sqlite:///{tmp_path / 'ingest.db'}"
    new_migrated_sqlite(url)
    engine = make_engine(url)
    yield make_session_factory(engine)
    engine.dispose()


@pytest.fixture
def world(db: sessionmaker[Session]) -> factories.World:
    """The accounts, subjects and cohort of :func:`factories.build_world`, committed."""
    with db() as session:
        world = factories.build_world(session)
        session.commit()
    return world
