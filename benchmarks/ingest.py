"""Live ingest benchmark (issue 4): durable throughput of the bridge path, and latency from the
emulator writing a sample to a browser's WebSocket receiving it.

Run: ``python3 benchmarks/ingest.py [--seconds 8] [--skip-latency] [--skip-postgres]``.

A real server (``forceskill serve`` in a subprocess, SQLite file with ``synchronous=FULL``)
is started on a fresh database. Then:

1. **Throughput** (issue 28 item 1). First the limits of this disk: one-row transactions of
   raw SQLite (WAL, ``synchronous=FULL``: one fsync each) per second, which times the batch
   size is the fsync-bound limit of one commit a batch; and raw ``sqlite3`` inserting the same
   batches (one row a batch holding its encoded block, one transaction each). Then the server:
   ``STATIONS`` bridge connections, each its own stream, send batches encoded before the clock
   starts as the bridge sends them (binary: a JSON header and the samples as one block),
   ``WINDOW`` ahead of their acknowledgements; the server checks and commits every batch before
   acking it, so acknowledged samples per second is durable ingest (goal: 200,000/s at 10,000-
   sample batches, the most a batch may hold). The analysis (calibration, tare, drift,
   segmentation) runs behind the acks in the same process, and is reported as it catches up.
   Then the bridge client itself, fed by a synthetic reader, for the cost of the client's
   per-sample work (a real scalpel gives at most 2 kHz). The stored sample count is checked
   against the acknowledged one after every run. Last, PostgreSQL: one ``forceskill serve``
   against two on one database (:func:`scale_ingest.measure_scale_ingest`), goal ratio >= 1.6.
2. **Latency.** ``scalpel-emu`` streams at 30 Hz and 1 kHz; the server reads its pty (serial
   ingest) and a WebSocket client receives the live ``samples`` messages. Latency of a sample =
   receipt time - (emulator start + device time); the emulator's clock is CLOCK_MONOTONIC from
   its start, taken when it prints its pty path (uncertainty about 1 ms). The same through the
   bridge (whose batches wait at most ``max_delay_s``). Reported: p50 / p99 against the goal
   (p99 <= 50 ms at 30 Hz). This is the method of ``benchmarks/live_latency.py``, which
   measures the issue-28 goal (p99 <= 15 ms at 1 kHz on every path, Redis included) with the
   same-run floor and where the milliseconds go; use that one for the live path.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import itertools
import json
import os
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import websockets.asyncio.client
from bench_site import add_recording_trials, seed_trainee
from scale_ingest import measure_scale_ingest
from sqlalchemy import func, select
from websockets.sync.client import connect

from forceskill.bridge import BridgeClient
from forceskill.instrument.emulator import EmulatorOptions, run_emulator
from forceskill.instrument.protocol import ChannelError, Protocol
from forceskill.instrument.reader import ReaderStats, Sample
from forceskill.instrument.sample_block import SampleBlock, encode_block
from forceskill.services.ingest.bridge import binary_batch
from forceskill.storage.engine import SQLITE_PRAGMAS, make_engine, make_session_factory
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import (
    StreamChunk,
)
from forceskill.storage.models_ingest import IngestStream

SECRET = "benchmark-secret-" + "x" * 32
PTY_PORTS = {"FORCESKILL_SERIAL_PORTS": "/dev/pts/*"}
"""The emulator's pseudo-terminals, which the server does not offer as serial ports by default."""
GOAL_SAMPLES_PER_S = 200_000
GOAL_TWO_PROCESSES = 1.6
GOAL_BATCH = 10_000
BATCH_SIZES = (10_000, 5_000, 1_000, 250)
STATIONS = 2
WINDOW = 8
GOAL_P99_MS_30HZ = 50.0


class Site:
    """A server subprocess on a fresh SQLite database with a trainee, a token and trials."""

    def __init__(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        self.path = folder / "bench.db"
        upgrade(f"sqlite:///{self.path}")
        self.db = make_session_factory(make_engine(f"sqlite:///{self.path}"))
        with self.db() as session:
            trainee = seed_trainee(session, SECRET, ["ingest", "read"])
        self.subject_id, self.token = trainee.subject_id, trainee.token
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            self.port = probe.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = (folder / "server.log").open("wb")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "forceskill.cli", "serve", "--database", str(self.path),
             "--port", str(self.port)],
            env={**os.environ, "FORCESKILL_SECRET_KEY": SECRET, **PTY_PORTS},
            stdout=self.log,
            stderr=self.log,
        )  # fmt: skip
        deadline = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen(f"{self.url}/api/v1/health", timeout=1):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise RuntimeError("the server did not start; see server.log") from None
                time.sleep(0.2)
        self._attempt = 0

    def new_trial(self) -> int:
        self._attempt += 1
        with self.db() as session:
            return add_recording_trials(
                session, self.subject_id, range(self._attempt, self._attempt + 1)
            )[0]

    def stored_samples(self, stream_id: str) -> int:
        with self.db() as session:
            total = session.scalar(
                select(func.sum(StreamChunk.n_samples)).where(StreamChunk.stream_id == stream_id)
            )
            return int(total or 0)

    def processed(self, stream_id: str) -> int:
        """Samples processed so far (the stream's processed_seq + 1; rest noise, no gaps)."""
        with self.db() as session:
            seq = session.scalar(
                select(IngestStream.processed_seq).where(IngestStream.stream_id == stream_id)
            )
            return -1 if seq is None else seq + 1

    def backlog(self) -> int:
        """Stored samples not yet processed, over all streams."""
        with self.db() as session:
            rows = session.execute(select(IngestStream.last_seq, IngestStream.processed_seq))
            return sum((last or -1) - (done or -1) for last, done in rows)

    def request(self, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(
            f"{self.url}{path}",
            data=data,
            method=method,
            headers={"Authorization": f"Bearer {self.token}", "Content-Type": "application/json"},
        )
        with urllib.request.urlopen(request, timeout=30) as response:
            return json.load(response)

    def close(self) -> None:
        self.process.kill()
        self.process.wait(10)
        self.log.close()


class SyntheticReader:
    """Stands in for ScalpelReader: rest samples as fast as the bridge's backlog allows."""

    def __init__(self, port: str, **_: object) -> None:
        self.port = port
        self.stats = ReaderStats(protocol=Protocol.FRAMED)
        self.info = None
        self.backlog = lambda: 0
        self._seq = 0
        self._rng = np.random.default_rng(0)

    def open(self) -> None:
        """Nothing to open."""

    def close(self) -> None:
        """Nothing to close."""

    def poll(self, timeout: float) -> list[Sample]:
        if self.backlog() > 20_000:
            time.sleep(0.001)
            return []
        noise = self._rng.integers(-10, 11, 2000).tolist()
        start, self._seq = self._seq, self._seq + 2000
        return [
            Sample(seq, seq, seq * 1000, 0.0, 10_000_000 + n, 5_000_000, 5_000_000 + n, None,
                   ChannelError.NONE, ChannelError.NONE)
            for seq, n in zip(range(start, start + 2000), noise, strict=True)
        ]  # fmt: skip


def throughput(site: Site, batch_samples: int, seconds: float) -> tuple[float, float, int, int]:
    """(durable samples/s, processed samples/s, acknowledged, stored) of one bridge run.

    Rates are measured over ``seconds`` after a one-second warm-up; the counts after the
    bridge has drained.
    """
    readers: list[SyntheticReader] = []

    def factory(port: str, **kwargs: object) -> SyntheticReader:
        readers.append(SyntheticReader(port, **kwargs))
        return readers[-1]

    client = BridgeClient(
        port="synthetic",
        server=site.url,
        token=site.token,
        trial_id=site.new_trial(),
        batch_samples=batch_samples,
        window=32,
        reader_factory=factory,  # type: ignore[arg-type]
    )
    readers[0].backlog = lambda: len(client.buffer.unacked()) * batch_samples
    runner = threading.Thread(target=client.run, kwargs={"drain_timeout": 120}, daemon=True)
    runner.start()
    time.sleep(1.0)
    acked0, processed0, start = (
        client.stats.acked_samples,
        site.processed(client.stream_id),
        time.monotonic(),
    )
    time.sleep(seconds)
    acked1, processed1, end = (
        client.stats.acked_samples,
        site.processed(client.stream_id),
        time.monotonic(),
    )
    client.stop()
    runner.join(180)
    elapsed = end - start
    stored = site.stored_samples(client.stream_id)
    return (
        (acked1 - acked0) / elapsed,
        (processed1 - processed0) / elapsed,
        client.stats.acked_samples,
        stored,
    )


def fsyncs_per_second(folder: Path, seconds: float) -> float:
    """One-row transactions per second of raw SQLite (WAL, synchronous=FULL): one fsync each."""
    with contextlib.closing(_raw_sqlite(folder / "fsync.db")) as raw:
        raw.execute("CREATE TABLE t (k INTEGER)")
        count, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            raw.execute("BEGIN IMMEDIATE")
            raw.execute("INSERT INTO t VALUES (?)", (count,))
            raw.execute("COMMIT")
            count += 1
        return count / (time.perf_counter() - start)


def raw_sqlite_rate(folder: Path, batch_samples: int, seconds: float) -> float:
    """Samples per second raw ``sqlite3`` stores as the server stores them: one row a batch
    holding its encoded block, one transaction (fsync) a batch."""
    with contextlib.closing(_raw_sqlite(folder / f"raw-{batch_samples}.db")) as raw:
        raw.execute(
            "CREATE TABLE chunk (id INTEGER PRIMARY KEY, stream_id TEXT, first_seq INTEGER, "
            "last_seq INTEGER, n_samples INTEGER, block BLOB, received_at TEXT, "
            "UNIQUE (stream_id, first_seq))"
        )
        stored, start = 0, time.perf_counter()
        for block in blocks(batch_samples):
            if time.perf_counter() - start >= seconds:
                break
            raw.execute("BEGIN IMMEDIATE")
            raw.execute(
                "INSERT INTO chunk (stream_id, first_seq, last_seq, n_samples, block, "
                "received_at) VALUES ('s', ?, ?, ?, ?, datetime('now'))",
                (block.first_seq, block.last_seq, len(block), encode_block(block)),
            )
            raw.execute("COMMIT")
            stored += len(block)
        return stored / (time.perf_counter() - start)


def _raw_sqlite(path: Path) -> sqlite3.Connection:
    raw = sqlite3.connect(path, isolation_level=None)
    for pragma in SQLITE_PRAGMAS:
        raw.execute(pragma)
    return raw


def blocks(batch_samples: int) -> Iterator[SampleBlock]:
    """Rest-noise batches of one stream, endlessly (the same data for every measurement)."""
    rng = np.random.default_rng(0)
    for first in itertools.count(0, batch_samples):
        seq = np.arange(first, first + batch_samples)
        yield SampleBlock(
            seq, seq * 1000, 10_000_000 + rng.integers(-10, 11, seq.size),
            np.full(seq.size, 5_000_000), np.zeros(seq.size, dtype=np.int64),
        )  # fmt: skip


async def _station(
    site: Site, trial_id: int, batch_samples: int, seconds: float
) -> tuple[str, int, float]:
    """Send binary batches for ``seconds``, ``WINDOW`` ahead of their acks, then take the
    last acks; returns (stream id, samples acknowledged, seconds until the last ack)."""
    stream_id = f"bench-{trial_id}"
    url = f"ws://127.0.0.1:{site.port}/api/v1/ingest/bridge"
    headers = {"Authorization": f"Bearer {site.token}"}
    source = blocks(batch_samples)
    acked = in_flight = 0
    async with websockets.asyncio.client.connect(
        url, additional_headers=headers, max_size=1 << 20
    ) as bridge:
        start = time.perf_counter()
        while True:
            sending = time.perf_counter() - start < seconds
            while sending and in_flight < WINDOW:
                block = next(source)
                header = {"type": "batch", "stream_id": stream_id, "trial_id": trial_id,
                          "first_seq": block.first_seq, "gaps": []}  # fmt: skip
                await bridge.send(binary_batch(header, block))
                in_flight += 1
            if not in_flight:
                return stream_id, acked, time.perf_counter() - start
            reply = json.loads(await bridge.recv())
            if reply.get("type") != "ack" or reply.get("duplicate"):
                raise RuntimeError(f"the server did not store a batch: {reply}")
            acked += reply["n_samples"]
            in_flight -= 1


def server_rate(site: Site, batch_samples: int, seconds: float) -> tuple[float, int, int]:
    """(durable samples/s, acknowledged, stored) of ``STATIONS`` streams sent at once."""
    trials = [site.new_trial() for _ in range(STATIONS)]

    async def run() -> list[tuple[str, int, float]]:
        return await asyncio.gather(*(_station(site, t, batch_samples, seconds) for t in trials))

    results = asyncio.run(run())
    acked = sum(n for _, n, _ in results)
    stored = sum(site.stored_samples(stream_id) for stream_id, _, _ in results)
    return acked / max(elapsed for _, _, elapsed in results), acked, stored


def goal(rate: float) -> str:
    met = "met" if rate >= GOAL_SAMPLES_PER_S else "NOT met"
    return f"goal {GOAL_SAMPLES_PER_S}: ratio {rate / GOAL_SAMPLES_PER_S:.2f} ({met})"


def throughput_report(folder: Path, seconds: float) -> None:
    """Durable ingest on SQLite against this disk's limits, then the analysis catching up."""
    fsyncs = fsyncs_per_second(folder, min(seconds, 3.0))
    print(f"this disk: {fsyncs:.0f} one-row commits/s of raw SQLite (synchronous=FULL)")
    print("durable ingest, one server process on SQLite (ack after commit, fsync on)")
    site = Site(folder / "throughput")
    try:
        for batch in BATCH_SIZES:
            raw = raw_sqlite_rate(folder, batch, min(seconds, 3.0))
            rate, acked, stored = server_rate(site, batch, seconds)
            if stored != acked:
                raise RuntimeError(f"{acked} samples acknowledged but {stored} stored")
            limit = fsyncs * batch
            print(
                f"  {batch:6d}-sample batches: server {rate:8.0f} samples/s  {goal(rate)}\n"
                f"  {'':21s}raw sqlite3 insert {raw:8.0f} (server/raw {rate / raw:.2f}); "
                f"fsync-bound limit {limit:9.0f} (server/limit {rate / limit:.2f}); "
                f"stored {stored} of {acked} acked"
            )
        for batch in (GOAL_BATCH, 1000):
            rate, processed, acked, stored = throughput(site, batch, seconds)
            print(
                f"  bridge client (synthetic reader), {batch}-sample batches: {rate:8.0f} "
                f"samples/s (stored {stored} of {acked} acked; analysed meanwhile "
                f"{processed:.0f} samples/s)"
            )
        backlog, start = site.backlog(), time.monotonic()
        while site.backlog() > 0 and time.monotonic() - start < 4 * seconds:
            time.sleep(0.5)
        left, spent = site.backlog(), time.monotonic() - start
        print(
            f"  analysis behind the acks: {backlog} samples waiting; {backlog - left} analysed "
            f"in {spent:.1f} s ({(backlog - left) / spent:.0f} samples/s), {left} left"
        )
    finally:
        site.close()


def postgres_report() -> None:
    """One against two ``forceskill serve`` processes on one PostgreSQL database."""
    result = measure_scale_ingest(stations=4, batches=10, batch_samples=GOAL_BATCH)
    acked = result["acked_samples_per_s"]
    ratio = result["acked_ratio_two_vs_one"]
    met = "met" if ratio >= GOAL_TWO_PROCESSES else "NOT met"
    print(
        f"durable ingest on PostgreSQL, {result['stations']} streams of {GOAL_BATCH}-sample "
        f"batches: one process {acked['1_process']} samples/s, two {acked['2_process']}; "
        f"two / one {ratio:.2f}  goal >= {GOAL_TWO_PROCESSES}: {met}  (rounds "
        f"{result['acked_rounds']}, load average {result['load_average_1min']} on "
        f"{result['cpus']} CPUs)"
    )


def collect_latencies(site: Site, trial_id: int, t0: float, seconds: float) -> np.ndarray:
    """Latency (s) of every sample the live socket delivers during ``seconds``.

    ``t0`` (when the emulator printed its pty path) can only be late, never early, if this
    process was slow to see that line; it is then moved back to the earliest arrival minus
    device time, so a late ``t0`` cannot produce negative latencies.
    """
    arrivals: list[tuple[float, float]] = []
    url = f"ws://127.0.0.1:{site.port}/api/v1/live/trials/{trial_id}"
    with connect(url, additional_headers={"Authorization": f"Bearer {site.token}"}) as live:
        json.loads(live.recv(timeout=10))  # hello
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                message = json.loads(live.recv(timeout=1.0))
            except TimeoutError:
                continue
            now = time.monotonic()
            if message["type"] == "samples":
                arrivals += [(now, t) for t in message["t"]]
    received, device = np.asarray(arrivals[1:]).T  # the first may predate the socket
    start = min(t0, float(np.min(received - device)))
    return received - (start + device)


def serial_latency(site: Site, rate_hz: int, seconds: float) -> np.ndarray:
    trial_id = site.new_trial()
    with run_emulator(EmulatorOptions(rate_hz=rate_hz, incisions=200)) as emulator:
        t0 = time.monotonic()
        session = site.request(
            "POST", "/api/v1/ingest/sessions", {"trial_id": trial_id, "port": emulator.path}
        )
        latencies = collect_latencies(site, trial_id, t0, seconds)
        site.request("POST", f"/api/v1/ingest/sessions/{session['id']}/stop")
    return latencies


def bridge_latency(site: Site, rate_hz: int, seconds: float, max_delay_s: float) -> np.ndarray:
    trial_id = site.new_trial()
    with run_emulator(EmulatorOptions(rate_hz=rate_hz, incisions=200)) as emulator:
        t0 = time.monotonic()
        client = BridgeClient(
            port=emulator.path,
            server=site.url,
            token=site.token,
            trial_id=trial_id,
            max_delay_s=max_delay_s,
            nominal_rate_hz=rate_hz,
        )
        runner = threading.Thread(target=client.run, daemon=True)
        runner.start()
        latencies = collect_latencies(site, trial_id, t0, seconds)
        client.stop()
        runner.join(30)
    return latencies


def describe(name: str, latencies: np.ndarray, goal_ms: float | None) -> None:
    p50, p99 = np.percentile(latencies * 1e3, [50, 99])
    goal = f"  goal p99 <= {goal_ms:.0f} ms: ratio {p99 / goal_ms:.2f}" if goal_ms else ""
    print(f"  {name:44s} n={latencies.size:6d}  p50 {p50:6.1f} ms  p99 {p99:6.1f} ms{goal}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="length of each run")
    parser.add_argument("--skip-latency", action="store_true")
    parser.add_argument("--skip-postgres", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        throughput_report(folder, args.seconds)
        if not args.skip_postgres:
            postgres_report()
        if args.skip_latency:
            return
        site = Site(folder / "latency")  # a fresh server: no analysis backlog
        try:
            print("latency, emulator write -> live WebSocket client receive")
            for rate_hz, seconds in ((30, max(args.seconds, 10.0)), (1000, args.seconds)):
                goal = GOAL_P99_MS_30HZ if rate_hz == 30 else None
                describe(
                    f"serial ingest, {rate_hz} Hz", serial_latency(site, rate_hz, seconds), goal
                )
                for delay in (0.05, 0.01):
                    describe(
                        f"bridge (max_delay {delay * 1e3:.0f} ms), {rate_hz} Hz",
                        bridge_latency(site, rate_hz, seconds, delay),
                        goal,
                    )
        finally:
            site.close()


if __name__ == "__main__":
    main()
