"""`forceskill backup` while a real `forceskill serve` ingests a live trial (bridge batches of
reference trial B, each acknowledged once stored, sent on while the backup runs), then
`forceskill restore` into another
database: every sample acknowledged before the backup began is there. SQLite (the online
backup API) and PostgreSQL (pg_dump / pg_restore)."""

from __future__ import annotations

import json
import subprocess
import sys
import tarfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from sqlalchemy import select
from tests.databases import new_migrated_sqlite
from tests.scaleout.servers import ServerProcess, bearer, postgres_database, seed_site
from tests.services.ingest.test_ingest_pipeline import reference_rows
from websockets.sync.client import connect

from forceskill.instrument.sample_block import decode_block
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.models import StreamChunk

pytestmark = pytest.mark.timeout(600)
STREAM = "bridge-backup"
BATCH = 50
CYCLES = 5  # trial B replayed five times (60 incisions, under the 64 a trial holds): 346 batches


def live_rows() -> list[list[int]]:
    """Raw rows of reference trial B replayed ``CYCLES`` times, sequence and clock running on."""
    rows, _ = reference_rows(sensitivity=3752.0)
    return [[seq, seq * 33_333, *rows[seq % len(rows)][2:]] for seq in range(CYCLES * len(rows))]


@contextmanager
def database(kind: str, folder: Path, name: str) -> Iterator[str]:
    """A fresh database of ``kind``: SQLite migrated if ``name`` is "live", else no file yet."""
    if kind == "sqlite":
        url = f"sqlite:///{folder / name}.db"
        if name == "live":
            new_migrated_sqlite(url)
        yield url
    else:
        with postgres_database() as url:
            yield url


class Bridge(threading.Thread):
    """Sends the rows in batches, each acknowledged before the next, until stopped; ``acked``
    is the last sequence number the server acknowledged (stored)."""

    def __init__(self, server: ServerProcess, token: str, trial_id: int) -> None:
        super().__init__(daemon=True)
        self.server, self.token, self.trial_id = server, token, trial_id
        self.acked = -1
        self.acknowledged = threading.Condition()
        self.stopping = threading.Event()

    def run(self) -> None:
        rows = live_rows()
        path = self.server.ws("/api/v1/ingest/bridge")
        with connect(path, additional_headers=bearer(self.token)) as bridge:
            for start in range(0, len(rows), BATCH):
                if self.stopping.is_set():
                    return
                batch = rows[start : start + BATCH]
                bridge.send(json.dumps({"type": "batch", "stream_id": STREAM,
                                        "trial_id": self.trial_id, "first_seq": batch[0][0],
                                        "samples": batch}))  # fmt: skip
                assert json.loads(bridge.recv(timeout=60))["type"] == "ack"
                with self.acknowledged:
                    self.acked = batch[-1][0]
                    self.acknowledged.notify_all()

    def wait_for(self, seq: int) -> None:
        with self.acknowledged:
            assert self.acknowledged.wait_for(lambda: self.acked >= seq, timeout=120)


def cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "forceskill.cli", *map(str, args)]
    return subprocess.run(command, capture_output=True, text=True, check=False, timeout=300)


def stored_rows(url: str) -> dict[int, list[int]]:
    """Sequence number -> stored raw row of the live stream."""
    engine = make_engine(url)
    with make_session_factory(engine)() as session:
        chunks = session.scalars(select(StreamChunk).where(StreamChunk.stream_id == STREAM))
        rows = {row[0]: row for chunk in chunks for row in decode_block(chunk.block).rows()}
    engine.dispose()
    return rows


@pytest.mark.parametrize("kind", ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_a_backup_during_a_live_trial_restores_every_acknowledged_sample(kind, tmp_path):
    rows = live_rows()
    archive = tmp_path / "site-backup.tar.gz"
    with database(kind, tmp_path, "live") as url:
        site = seed_site(url)
        server = ServerProcess(tmp_path / "server.log", {"FORCESKILL_DATABASE_URL": url})
        server.spawn()
        bridge = Bridge(server, site.token, site.trial_id)
        try:
            server.wait_ready()
            bridge.start()
            bridge.wait_for(10 * BATCH - 1)  # streaming: a few batches stored
            acknowledged_before = bridge.acked  # the backup begins after this acknowledgement
            made = cli("backup", archive, "--database", url)
            assert made.returncode == 0, made.stderr
        finally:
            bridge.stopping.set()
            bridge.join(timeout=120)
            server.stop()
        with tarfile.open(archive) as tar:
            names = tar.getnames()
            manifest = json.load(tar.extractfile("manifest.json"))  # type: ignore[arg-type]
        expected_member = "database.sqlite3" if kind == "sqlite" else "database.pgdump"
        assert sorted(names) == sorted(["manifest.json", expected_member])
        assert manifest["database"] == ("sqlite" if kind == "sqlite" else "postgresql")
        assert manifest["media"] is False

    with database(kind, tmp_path, "restored") as target:
        if kind == "postgres":  # the helper's database is migrated: not empty
            refused = cli("restore", archive, "--database", target)
            assert refused.returncode == 1 and "not empty" in refused.stderr
        replace = ["--replace"] if kind == "postgres" else []
        restored = cli("restore", archive, "--database", target, *replace)
        assert restored.returncode == 0, restored.stderr
        stored = stored_rows(target)
        for seq in range(acknowledged_before + 1):
            assert stored.get(seq) == rows[seq], f"sample {seq} lost or changed"
        assert cli("db", "current", "--database", target).returncode == 0
