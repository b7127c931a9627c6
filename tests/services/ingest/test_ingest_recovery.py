"""Recovery does not wait for traffic (issue 21 row 7): bridge batches a killed server stored but
did not analyse are analysed as soon as a server starts, without any new batch, on a committed
SQLite file and a committed PostgreSQL database."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker
from tests import factories
from tests.services.ingest.test_ingest_pipeline import reference_rows, trainee
from tests.services.jobs_support import committed_database

from forceskill.api.app import create_app
from forceskill.api.routers.ingest import ingest_registry
from forceskill.services.ingest import IngestRegistry, accept_batch
from forceskill.services.ingest.live import LiveHub
from forceskill.settings import Settings
from forceskill.storage.base import utcnow
from forceskill.storage.engine import transaction
from forceskill.storage.models import Incision
from forceskill.storage.models_ingest import IngestLease, IngestStream

pytestmark = pytest.mark.timeout(300)

STREAM = "bridge-killed"
ANALYSED, STORED = 700, 1500
"""Samples analysed before the kill (two cuts of trial B) and stored in all (five cuts)."""


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def db(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[sessionmaker[Session]]:
    """A fresh migrated database whose transactions commit (the servers' threads share it)."""
    yield from committed_database(request.param, tmp_path)


def post(registry: IngestRegistry, world: factories.World, trial_id: int, rows) -> None:  # type: ignore[no-untyped-def]
    for start in range(0, len(rows), 100):
        batch = rows[start : start + 100]
        accept_batch(registry, trainee(world), stream_id=STREAM, trial_id=trial_id,
                     first_seq=batch[0][0], samples=batch)  # fmt: skip


def killed_while_streaming(
    db: sessionmaker[Session], world: factories.World, lease_left_s: float
) -> int:
    """A stream as a SIGKILL leaves it: its first cuts analysed, a stored tail not analysed,
    the lease still naming the dead process (running out in ``lease_left_s``); its row's pk."""
    with db() as session:
        trial = factories.recording_trial(session, world.subject.id)
        session.commit()
    rows, _ = reference_rows(sensitivity=3752.0)
    alive = IngestRegistry(db, LiveHub())
    post(alive, world, trial.id, rows[:ANALYSED])
    assert alive.drain(120)
    alive.close()
    killed = IngestRegistry(db, LiveHub())
    killed.close()  # stores, and dies before analysing
    post(killed, world, trial.id, rows[ANALYSED:STORED])
    with transaction(db) as session:
        stream_pk = session.scalar(select(IngestStream.id).where(IngestStream.stream_id == STREAM))
        session.execute(
            update(IngestLease)
            .where(IngestLease.stream_pk == stream_pk)
            .values(owner="killed-process", expires_at=utcnow() + timedelta(seconds=lease_left_s))
        )
    assert analysis(db, stream_pk)[:2] == (ANALYSED - 1, [1, 2])
    return stream_pk


def analysis(db: sessionmaker[Session], stream_pk: int) -> tuple[int | None, list[int], str | None]:
    """The stream's processed_seq, its trial's incision indices and the lease's owner."""
    with db() as session:
        stream = session.get_one(IngestStream, stream_pk)
        indices = session.scalars(
            select(Incision.index)
            .where(Incision.trial_id == stream.trial_id)
            .order_by(Incision.index)
        )
        return stream.processed_seq, list(indices), session.get_one(IngestLease, stream_pk).owner


def test_a_starting_server_analyses_the_tail_a_killed_one_stored(db, world) -> None:
    stream_pk = killed_while_streaming(db, world, lease_left_s=-1.0)  # restarted after 10 s
    url = db.kw["bind"].url.render_as_string(hide_password=False)
    app = create_app(Settings(database_url=url, secret_key="k" * 48))
    try:
        with TestClient(app):  # started; no batch is sent
            assert ingest_registry(app).drain(120)
            assert analysis(db, stream_pk) == (STORED - 1, [1, 2, 3, 4, 5], None)
    finally:
        app.state.engine.dispose()
    with db() as session:
        assert session.get_one(IngestLease, stream_pk).takeovers == 1


def test_a_server_restarted_within_the_lease_takes_the_stream_when_the_lease_runs_out(
    db, world
) -> None:
    stream_pk = killed_while_streaming(db, world, lease_left_s=1.0)  # restarted at once
    registry = IngestRegistry(db, LiveHub())
    try:
        registry.recover()
        assert registry.drain(120)  # waits for the dead holder's lease, then analyses
        assert analysis(db, stream_pk) == (STORED - 1, [1, 2, 3, 4, 5], None)
    finally:
        registry.close()
