"""Live ingest benchmark (issue 4): durable throughput of the bridge path, and latency from the
emulator writing a sample to a browser's WebSocket receiving it.

Run: ``python3 benchmarks/ingest.py [--seconds 8]``.

A real server (``forceskill serve`` in a subprocess, SQLite file with ``synchronous=FULL``)
is started on a fresh database. Then:

1. **Throughput.** A :class:`~forceskill.bridge.BridgeClient` fed by a synthetic reader (no
   serial port can go faster than 2 kHz) streams rest-noise samples; the server validates,
   calibrates, tares, compensates drift, segments and commits every batch before acking it.
   Reported: acknowledged (= durably stored) samples per second for 1000- and 250-sample
   batches, against the goal (50,000/s) and against a naive run with one commit per sample
   (batches of 1). The stored sample count is checked against the acknowledged one.
2. **Latency.** ``scalpel-emu`` streams at 30 Hz and 1 kHz; the server reads its pty (serial
   ingest) and a WebSocket client receives the live ``samples`` messages. Latency of a sample =
   receipt time - (emulator start + device time); the emulator's clock is CLOCK_MONOTONIC from
   its start, taken when it prints its pty path (uncertainty about 1 ms). The same through the
   bridge (whose batches wait at most ``max_delay_s``). Reported: p50 / p99 against the goal
   (p99 <= 50 ms at 30 Hz).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
from bench_site import add_recording_trials, seed_trainee
from sqlalchemy import func, select
from websockets.sync.client import connect

from forceskill.bridge import BridgeClient
from forceskill.instrument.emulator import EmulatorOptions, run_emulator
from forceskill.instrument.protocol import ChannelError, Protocol
from forceskill.instrument.reader import ReaderStats, Sample
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import (
    StreamChunk,
)
from forceskill.storage.models_ingest import IngestStream

SECRET = "benchmark-secret-" + "x" * 32
PTY_PORTS = {"FORCESKILL_SERIAL_PORTS": "/dev/pts/*"}
"""The emulator's pseudo-terminals, which the server does not offer as serial ports by default."""
GOAL_SAMPLES_PER_S = 50_000
GOAL_P99_MS_30HZ = 50.0


class Site:
    """A server subprocess on a fresh SQLite database with a trainee, a token and trials."""

    def __init__(self, folder: Path) -> None:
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
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        site = Site(Path(folder))
        try:
            print("durable throughput through the bridge path (ack after commit, fsync on)")
            naive, _, naive_acked, naive_stored = throughput(site, 1, min(args.seconds, 4.0))
            print(
                f"  {'one commit per sample (naive baseline)':40s} {naive:8.0f} samples/s"
                f"  (stored {naive_stored} of {naive_acked} acked)"
            )
            for batch in (1000, 250):
                rate, processed, acked, stored = throughput(site, batch, args.seconds)
                print(
                    f"  {f'{batch}-sample batches':40s} {rate:8.0f} samples/s"
                    f"  goal {GOAL_SAMPLES_PER_S}: ratio {rate / GOAL_SAMPLES_PER_S:.2f}"
                    f"  vs naive: x{rate / naive:.0f}  (stored {stored} of {acked} acked;"
                    f" processed meanwhile {processed:.0f} samples/s)"
                )
            start, backlog = time.monotonic(), site.backlog()
            while site.backlog() > 0:
                time.sleep(0.5)
            print(
                f"  processing caught up with a backlog of {backlog} samples in"
                f" {time.monotonic() - start:.1f} s (processing runs behind the acks)"
            )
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
