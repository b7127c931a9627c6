"""A real `forceskill serve` process SIGKILLed with a stored, unanalysed tail, then started again
on the same PostgreSQL database: the restarted server analyses the tail with no batch sent to it
(issue 21 row 7). The test holds the stream's lease row locked while the tail is stored, so the
kill lands before its analysis whatever the machine's speed. Deadlines and polling only."""

from __future__ import annotations

import json
import signal
import time
from collections.abc import Callable
from pathlib import Path

import psycopg
import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker
from tests.scaleout.servers import ServerProcess, bearer, postgres_database, seed_site
from tests.services.ingest.test_ingest_pipeline import reference_rows
from websockets.sync.client import ClientConnection, connect

from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.models import Incision
from forceskill.storage.models_ingest import IngestStream

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(600)]

STREAM = "bridge-restart"
ANALYSED, STORED = 700, 1500
"""Samples analysed before the kill (two cuts of trial B) and stored in all (five cuts)."""


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


def send(bridge: ClientConnection, trial_id: int, rows: list[list[int]]) -> None:
    """Send ``rows`` in batches of 100, each acknowledged (stored) before the next."""
    for start in range(0, len(rows), 100):
        batch = rows[start : start + 100]
        bridge.send(json.dumps({"type": "batch", "stream_id": STREAM, "trial_id": trial_id,
                                "first_seq": batch[0][0], "samples": batch}))  # fmt: skip
        assert json.loads(bridge.recv(timeout=60))["type"] == "ack"


def analysed(db: sessionmaker[Session]) -> tuple[int | None, int | None, list[int]]:
    """The stream's processed_seq and last_seq, and its trial's incision indices."""
    with db() as session:
        stream = session.scalar(select(IngestStream).where(IngestStream.stream_id == STREAM))
        if stream is None:
            return None, None, []
        indices = session.scalars(
            select(Incision.index)
            .where(Incision.trial_id == stream.trial_id)
            .order_by(Incision.index)
        )
        return stream.processed_seq, stream.last_seq, list(indices)


def test_a_restarted_server_analyses_the_tail_the_killed_one_stored(tmp_path: Path) -> None:
    rows, _ = reference_rows(sensitivity=3752.0)
    with postgres_database() as url:
        site = seed_site(url)
        engine = make_engine(url)
        db = make_session_factory(engine)
        env = {"FORCESKILL_DATABASE_URL": url}
        killed = ServerProcess(tmp_path / "killed.log", env)
        try:
            killed.spawn()
            killed.wait_ready()
            path, headers = killed.ws("/api/v1/ingest/bridge"), bearer(site.token)
            with connect(path, additional_headers=headers) as bridge:
                send(bridge, site.trial_id, rows[:ANALYSED])
                wait_until(lambda: analysed(db)[0] == ANALYSED - 1, 120, "the first cuts")
                with psycopg.connect(url.replace("+psycopg", "")) as holder:
                    holder.execute(  # the server's next lease take waits for this lock
                        "SELECT 1 FROM ingest_lease JOIN ingest_stream ON ingest_stream.id ="
                        " ingest_lease.stream_pk WHERE ingest_stream.stream_id = %s"
                        " FOR UPDATE OF ingest_lease",
                        (STREAM,),
                    )
                    send(bridge, site.trial_id, rows[ANALYSED:STORED])
                    killed.stop(signal.SIGKILL)
            assert analysed(db) == (ANALYSED - 1, STORED - 1, [1, 2])
        finally:
            killed.stop()
        restarted = ServerProcess(tmp_path / "restarted.log", env)
        try:
            restarted.spawn()
            restarted.wait_ready()
            wait_until(lambda: analysed(db)[0] == STORED - 1, 120, "the stored tail's analysis")
            assert analysed(db) == (STORED - 1, STORED - 1, [1, 2, 3, 4, 5])
        finally:
            restarted.stop()
            engine.dispose()
