"""Acceptance of ingest on any worker (issue 13 item 4): two real `forceskill serve` processes
and one `forceskill worker` on one fresh PostgreSQL database and Redis prefix; the real
`forceskill bridge --server A,B` reads the emulated scalpel on a pty and streams to A while
chromium watches the trial's live page on B; A is SIGKILLed mid-trial. The bridge fails over to
B and resends what A did not acknowledge, B takes the stream's analysis over from the stored
chunks, the trial completes with all its incisions, every acknowledged sample is stored exactly
once and the trial is fitted exactly once (by the job worker); the page on B drew the trace and
cards before and after the kill and opens the fitted trial's report. Deadlines and polling only."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from datetime import datetime
from pathlib import Path

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker
from tests.scaleout.live_browser import browser_login, open_live_page
from tests.scaleout.servers import (
    ServerProcess,
    broker_env,
    postgres_database,
    redis_prefix,
    running,
    seed_site,
)

from forceskill.instrument.emulator import EmulatorOptions, run_emulator
from forceskill.instrument.sample_block import decode_block
from forceskill.reference_data import data_dir
from forceskill.storage.base import utcnow
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.models import Incision, ModelFit, StreamChunk, Trial, TrialStatus
from forceskill.storage.models_ingest import IngestGap, IngestStream
from forceskill.storage.models_jobs import Job

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(900)]

RATE_HZ = 100
"""Emulated sample rate: reference trial B then lasts about 35 s, so A dies mid-trial."""
BRIDGE_SECONDS = 90
"""How long the bridge reads (the trial, the fail-over and the lease's expiry fit well in it)."""
SUMMARY = re.compile(
    r"read (\d+) samples; (\d+) acknowledged; (\d+) batches unacknowledged; (\d+) resent; "
    r"(\d+) failovers"
)


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


def spawn_worker(env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    """One `forceskill worker` (the scale-out job worker) on the site's database and broker."""
    with log.open("ab") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "forceskill.cli", "worker", "--threads", "1"],
            env={**os.environ, **env},
            stdout=out,
            stderr=subprocess.STDOUT,
        )


def spawn_bridge(pty: str, servers: str, token: str, trial_id: int) -> subprocess.Popen[str]:
    """`forceskill bridge` on the emulator's pty, failing over between ``servers``."""
    return subprocess.Popen(
        [sys.executable, "-m", "forceskill.cli", "bridge", "--port", pty, "--server", servers,
         "--token", token, "--trial", str(trial_id), "--rate", str(RATE_HZ),
         "--batch-samples", "50", "--duration", str(BRIDGE_SECONDS)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )  # fmt: skip


def incisions(db: sessionmaker[Session], trial_id: int) -> list[int]:
    with db() as session:
        return list(
            session.scalars(
                select(Incision.index).where(Incision.trial_id == trial_id).order_by(Incision.index)
            )
        )


def trial_status(db: sessionmaker[Session], trial_id: int) -> TrialStatus:
    with db() as session:
        return session.get_one(Trial, trial_id).status


def stored(db: sessionmaker[Session], trial_id: int, after: datetime) -> tuple[list[int], int]:
    """Every stored sample's sequence number, and how many chunks were stored after ``after``."""
    with db() as session:
        chunks = list(session.scalars(select(StreamChunk).where(StreamChunk.trial_id == trial_id)))
        seqs = sorted(s for chunk in chunks for s in decode_block(chunk.block).seq.tolist())
        return seqs, sum(chunk.received_at > after for chunk in chunks)


LIVE_DRAWN = """(n) => document.querySelectorAll("#incisions .mini-plot").length >= n
  && window.forceskillLive.force.length > 0"""


def samples_seen(frames: list[dict]) -> list[int]:
    """The sequence numbers of every live sample the page received (0 before the first)."""
    return [0, *(seq for f in frames if f["type"] == "samples" for seq in f["seq"])]


def test_a_killed_server_fails_over_and_the_trial_is_stored_and_fitted_exactly_once(
    tmp_path: Path, page
) -> None:  # type: ignore[no-untyped-def]
    with redis_prefix() as (client, prefix), postgres_database() as url:
        site = seed_site(url)
        engine = make_engine(url)
        db = make_session_factory(engine)
        env = broker_env(prefix, url)
        a = ServerProcess(tmp_path / "a.log", env)
        b = ServerProcess(tmp_path / "b.log", env)
        worker_log = tmp_path / "worker.log"
        worker = spawn_worker(env, worker_log)
        try:
            with running([a, b]):
                wait_until(lambda: "job worker started" in worker_log.read_text(), 180, "worker")
                browser_login(page, b, site.emails["trainee"])
                frames = open_live_page(page, b, site.trial_id, client, prefix)
                replay = EmulatorOptions(
                    rate_hz=RATE_HZ, script=data_dir() / "forces.csv", trial="B",
                    force_scale=4.0, script_rate_hz=RATE_HZ, pause_s=1.0, lossless=True,
                )  # fmt: skip
                with run_emulator(replay) as emulator:
                    bridge = spawn_bridge(
                        emulator.path, f"{a.url},{b.url}", site.token, site.trial_id
                    )
                    wait_until(lambda: len(incisions(db, site.trial_id)) >= 2, 180, "two cuts")
                    page.wait_for_function(LIVE_DRAWN, arg=1, timeout=120_000)  # through Redis
                    a.stop(signal.SIGKILL)
                    killed_at = utcnow()
                    assert trial_status(db, site.trial_id) is TrialStatus.RECORDING  # mid-trial
                    seen_before_kill = max(samples_seen(frames))
                    output, _ = bridge.communicate(timeout=BRIDGE_SECONDS + 120)
                assert bridge.returncode == 0, output
                wait_until(
                    lambda: trial_status(db, site.trial_id) is TrialStatus.FITTED, 300, "the fit"
                )
                # the page on B kept drawing after A died (B's own analysis now), and on
                # `fitted` it opens the report; live messages are at most once, so a card A
                # analysed just before it died may be missing, the report has them all
                report = f"/trial?id={site.trial_id}"
                page.wait_for_url(lambda address: address.endswith(report), timeout=120_000)
                assert max(samples_seen(frames)) > seen_before_kill
        finally:
            worker.send_signal(signal.SIGTERM)
            worker.wait(timeout=60)
        summary = SUMMARY.search(output)
        assert summary is not None, output
        read, acked, unacked, _, failovers = (int(group) for group in summary.groups())
        assert unacked == 0 and acked == read and failovers >= 1
        seqs, after_kill = stored(db, site.trial_id, killed_at)
        assert len(seqs) == acked and len(set(seqs)) == len(seqs)  # each sample once
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # and none missing
        assert after_kill > 0  # B stored the rest
        assert incisions(db, site.trial_id) == list(range(1, 13))
        with db() as session:
            stream = session.scalar(
                select(IngestStream).where(IngestStream.trial_id == site.trial_id)
            )
            assert stream.samples == acked and stream.error is None
            assert session.scalar(select(func.count(IngestGap.id))) == 0
            fits = select(func.count(ModelFit.id)).where(ModelFit.trial_id == site.trial_id)
            assert session.scalar(fits) == 1
            jobs = select(Job.worker).where(Job.key.startswith(f"fit:trial:{site.trial_id}:"))
            (fitted_by,) = session.scalars(jobs)
            assert f":{worker.pid}:" in (fitted_by or "")  # the job worker, not an API process
        engine.dispose()
