"""Aggregate durable ingest with two API processes against one (issue 13 item 4), in one run.

Run: ``python3 benchmarks/scale_ingest.py [--stations 4] [--batches 10] [--batch-samples 10000]
[--rounds 2]``; ``benchmarks/scale.py`` calls :func:`measure_scale_ingest` and prints its dict.

Two ``forceskill serve`` processes, A and B, run on one fresh PostgreSQL database (no broker:
storing a batch needs none). ``stations`` bridge connections (one per recording trial, each its
own stream) send pre-encoded binary batches of rest-noise samples, ``window`` batches ahead of
their acknowledgements, as the bridge does. A server acknowledges a batch only after committing it,
so acknowledged samples per second is durable throughput. Configurations: every station on A
(one process), then stations split evenly over A and B (two processes); the same two processes
run throughout, B idle in the first. Rounds run in ABBA order (1, 2, 2, 1, ...) so a drift of
the machine's load or of the database's size weighs on both alike. After each run the stored
samples are counted and must equal the acknowledged ones, and the next run starts only once
the servers have analysed everything stored. Reported per configuration (mean over rounds,
and each round): acknowledged samples/s (durable ingest), analysed samples/s (from the first
batch sent until every sample is analysed), and the ratios two / one.

Each server runs in a session of its own: with Linux autogroup scheduling (the default) every
process of one session shares one CPU share, so two servers started as this script's children
would split one share between them, where two separately run services (as a deployment runs
them) each get one. The load generator runs in this process on the same machine: on few,
shared cores it competes with the servers, so the ratio is what this machine gives under its
load (the 1-minute load average is reported), not a property of the code alone.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from bench_site import add_recording_trials, fresh_postgres_database, seed_trainee
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker
from websockets.asyncio.client import connect

from forceskill.instrument.sample_block import SampleBlock
from forceskill.services.ingest.bridge import binary_batch
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.models import (
    StreamChunk,
)
from forceskill.storage.models_ingest import IngestStream

SECRET = "scale-ingest-benchmark-" + "x" * 32
BRIDGE = "/api/v1/ingest/bridge"


class Site:
    """The benchmark's trainee (with an ingest token) and their recording trials."""

    def __init__(self, db: sessionmaker[Session]) -> None:
        self.db = db
        self._attempts = 0
        with db() as session:
            trainee = seed_trainee(session, SECRET, ["ingest"])
        self.subject_id, self.token = trainee.subject_id, trainee.token

    def new_trials(self, n: int) -> list[int]:
        """``n`` new recording trials (30 Hz)."""
        first, self._attempts = self._attempts + 1, self._attempts + n
        with self.db() as session:
            return add_recording_trials(session, self.subject_id, range(first, first + n))

    def wait_analysed(self, timeout: float = 600.0) -> None:
        """Wait until every stored sample is analysed, so no run pays for another's backlog."""
        deadline = time.monotonic() + timeout
        behind = (
            select(func.count(IngestStream.id))
            .where(IngestStream.last_seq.is_not(None))
            .where(
                (IngestStream.processed_seq.is_(None))
                | (IngestStream.processed_seq < IngestStream.last_seq)
            )
        )
        while True:
            with self.db() as session:
                if not session.scalar(behind):
                    return
            if time.monotonic() > deadline:
                raise RuntimeError("the servers did not catch up with their analysis")
            time.sleep(0.2)

    def stored(self, stream_ids: Sequence[str]) -> int:
        """Samples stored in these streams."""
        with self.db() as session:
            total = session.scalar(
                select(func.sum(StreamChunk.n_samples)).where(StreamChunk.stream_id.in_(stream_ids))
            )
            return int(total or 0)


@contextmanager
def servers(database_url: str, folder: Path, n: int) -> Iterator[list[str]]:
    """``n`` `forceskill serve` processes on the database; yields their base URLs."""
    ports, processes = [], []
    for k in range(n):
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            ports.append(probe.getsockname()[1])
        with (folder / f"server-{k}.log").open("wb") as log:
            processes.append(
                subprocess.Popen(
                    [sys.executable, "-m", "forceskill.cli", "serve", "--port", str(ports[-1])],
                    env={
                        **os.environ,
                        "FORCESKILL_SECRET_KEY": SECRET,
                        "FORCESKILL_DATABASE_URL": database_url,
                    },
                    stdout=log,
                    stderr=log,
                    start_new_session=True,  # its own CPU share, like a separately run service
                )
            )
    urls = [f"http://127.0.0.1:{port}" for port in ports]
    try:
        for url in urls:
            _wait_ready(url)
        yield urls
    finally:
        for process in processes:
            process.terminate()
        for process in processes:
            process.wait(60)


def _wait_ready(url: str, timeout: float = 180.0) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(f"{url}/api/v1/health", timeout=2):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise RuntimeError(f"{url} did not start") from None
            time.sleep(0.2)


def station_messages(trial_id: int, batches: int, batch_samples: int) -> tuple[str, list[bytes]]:
    """One station's stream id and its batches, encoded as the bridge sends them (binary: a
    JSON header and the samples as one block) before the clock starts."""
    stream_id = f"bench-{uuid.uuid4().hex[:16]}"
    rng = np.random.default_rng(trial_id)
    messages = []
    for b in range(batches):
        seq = np.arange(b * batch_samples, (b + 1) * batch_samples)
        block = SampleBlock(
            seq, seq * 33_333, 10_000_000 + rng.integers(-10, 11, seq.size),
            np.full(seq.size, 5_000_000), np.zeros(seq.size, dtype=np.int64),
        )  # fmt: skip
        header = {"type": "batch", "stream_id": stream_id, "trial_id": trial_id,
                  "first_seq": int(seq[0]), "gaps": []}  # fmt: skip
        messages.append(binary_batch(header, block))
    return stream_id, messages


async def _station(url: str, token: str, messages: list[bytes], window: int) -> int:
    """Send every batch, at most ``window`` unacknowledged; returns the samples acknowledged."""
    acked = 0
    ws_url = url.replace("http://", "ws://", 1) + BRIDGE
    headers = {"Authorization": f"Bearer {token}"}
    async with connect(ws_url, additional_headers=headers, max_size=1 << 20) as bridge:
        sent = 0
        while sent < min(window, len(messages)):
            await bridge.send(messages[sent])
            sent += 1
        for _ in messages:
            reply = json.loads(await bridge.recv())
            if reply.get("type") != "ack":
                raise RuntimeError(f"the server refused a batch: {reply}")
            acked += reply["n_samples"]
            if sent < len(messages):
                await bridge.send(messages[sent])
                sent += 1
    return acked


async def _run(
    targets: Sequence[str], token: str, streams: Sequence[list[bytes]], window: int
) -> tuple[int, float]:
    """All stations at once (station k on ``targets[k]``); returns (acked samples, seconds)."""
    start = time.perf_counter()
    acked = await asyncio.gather(
        *(_station(url, token, msgs, window) for url, msgs in zip(targets, streams, strict=True))
    )
    return sum(acked), time.perf_counter() - start


def _measure(
    site: Site,
    targets: Sequence[str],
    stations: int,
    batches: int,
    batch_samples: int,
    window: int,
) -> tuple[float, float]:
    """One run once the servers are idle: station k streams to ``targets[k % len]``; returns
    (acknowledged samples/s, analysed samples/s) after checking that exactly the acknowledged
    samples are stored."""
    site.wait_analysed()
    trials = site.new_trials(stations)
    encoded = [station_messages(t, batches, batch_samples) for t in trials]
    to = [targets[k % len(targets)] for k in range(stations)]
    start = time.perf_counter()
    acked, seconds = asyncio.run(_run(to, site.token, [m for _, m in encoded], window))
    stored = site.stored([stream_id for stream_id, _ in encoded])
    if stored != acked or acked != stations * batches * batch_samples:
        raise RuntimeError(f"acknowledged {acked} samples but {stored} are stored")
    site.wait_analysed()
    return acked / seconds, acked / (time.perf_counter() - start)


def measure_scale_ingest(
    stations: int = 4,
    batches: int = 10,
    batch_samples: int = 10_000,
    window: int = 8,
    rounds: int = 2,
) -> dict[str, Any]:
    """Durable samples/s acknowledged by one API process and by two on one database."""
    if not (1 <= stations <= 64 and 1 <= batches <= 10_000 and 1 <= batch_samples <= 10_000):
        raise ValueError("need 1-64 stations, 1-10,000 batches of 1-10,000 samples")
    if not (1 <= window <= 64 and 1 <= rounds <= 10):
        raise ValueError("need a window of 1-64 batches and 1-10 rounds")
    order = [n for k in range(rounds) for n in ((1, 2) if k % 2 == 0 else (2, 1))]  # ABBA
    rates: dict[int, list[tuple[float, float]]] = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as folder, fresh_postgres_database() as url:
        engine = make_engine(url)
        site = Site(make_session_factory(engine))
        with servers(url, Path(folder), 2) as (a, b):
            _measure(site, [a, b], 2, 2, batch_samples, window)  # warm-up: both, not counted
            for processes in order:
                targets = [a if processes == 1 or k % 2 == 0 else b for k in range(stations)]
                rates[processes].append(
                    _measure(site, targets, stations, batches, batch_samples, window)
                )
        engine.dispose()
    acked = {n: [a for a, _ in rates[n]] for n in rates}
    analysed = {n: [b for _, b in rates[n]] for n in rates}
    return {
        "database": "postgresql",
        "stations": stations,
        "samples_per_run": stations * batches * batch_samples,
        "batch_samples": batch_samples,
        "order": order,
        "acked_samples_per_s": {f"{n}_process": round(float(np.mean(acked[n]))) for n in acked},
        "acked_rounds": {f"{n}_process": [round(r) for r in acked[n]] for n in acked},
        "acked_ratio_two_vs_one": round(float(np.mean(acked[2]) / np.mean(acked[1])), 3),
        "analysed_samples_per_s": {
            f"{n}_process": round(float(np.mean(analysed[n]))) for n in analysed
        },
        "analysed_ratio_two_vs_one": round(float(np.mean(analysed[2]) / np.mean(analysed[1])), 3),
        "cpus": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stations", type=int, default=4)
    parser.add_argument("--batches", type=int, default=10)
    parser.add_argument("--batch-samples", type=int, default=10_000)
    parser.add_argument("--window", type=int, default=8)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    result = measure_scale_ingest(
        args.stations, args.batches, args.batch_samples, args.window, args.rounds
    )
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
