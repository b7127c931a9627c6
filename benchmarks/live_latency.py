"""Live latency from the sensor to a browser's socket on every path (issue 28), and where it goes.

Run: ``python3 benchmarks/live_latency.py [--seconds 8] [--rate 1000] [--baseline-backend DIR]``.
Needs PostgreSQL at 127.0.0.1:5432 and Redis at 127.0.0.1:6379 for the path across processes.

**One method for every path** (it replaces the two that disagreed: ``benchmarks/ingest.py``
timed serial ingest from the emulator's clock, ``benchmarks/scale_live.py`` timed one-sample
bridge batches from when the script sent them, so neither saw the bridge's batching, and the
second counted the commit but not the device): ``scalpel-emu`` streams at ``--rate``; a sample's
latency is the moment a live WebSocket client in this process receives the ``samples`` message
holding it minus the moment the emulator sampled it (the emulator's CLOCK_MONOTONIC start, the
same clock as :func:`time.monotonic`, plus the sample's device time). The start is taken when
the emulator prints its pty path, and moved back to the earliest arrival if that is earlier, so
a late start can only shorten latencies (by about 1 ms at most). Every sample of every message
counts, so a sample that waited for the display rate counts its wait. Paths (servers are
``forceskill serve`` subprocesses, the bridge is ``forceskill bridge`` in a subprocess):

* ``serial``: the embedded server (SQLite, ``synchronous=FULL``) reads the emulator's pty;
* ``bridge``: ``forceskill bridge`` reads the pty and streams to that server, which stores each
  batch (commit, then ack) and analyses it before pushing it live;
* ``redis serial`` / ``redis bridge``: the same into server P of two processes on PostgreSQL
  sharing Redis, watched on Q, so every message crosses P's publisher, Redis and Q's subscriber
  (a second client on P gives the in-process latency of the same samples).

Same-run baselines: the **floor**, this process reading an emulator's pty itself (the sensor ->
host part no server can beat on this machine now: it shows the machine's load); and, with
``--baseline-backend`` (e.g. ``/work/main/backend``, another checkout's ``backend`` folder), the
same paths with servers and bridges run from that tree, interleaved with ours, printed as ratios.

**Where the milliseconds go** (printed per path): ``read`` sensor -> bytes read on the host and
``decode`` bytes -> samples (the floor run's reader), ``calibrate`` counts -> tared, drift
compensated newtons and online segmentation (:class:`StreamPipeline` on those samples),
``publish`` the hub's handoff from the ingest thread to the socket's event loop and its wait for
the display rate (a :class:`LiveHub` subscription on an event loop here), ``bridge batch`` a
sample's wait for its batch to be sealed (:class:`BatchBuffer` on the same arrivals),
``store + ack`` a batch's commit-then-ack (batches of ``rate / 100`` samples sent to the server
100 times a second), ``fan-out`` receipt on Q minus receipt on P of the same sample, and ``rest``
the path's median minus the medians of its stages: the server's and the client's threads
waiting to be scheduled (each path wakes three or four of them per message; on a loaded machine
each wake-up waits for a core), the event loop, JSON, socket send and receive. Stage
percentiles do not add up to the path's: the tail of one stage rarely meets another's. Each
server set first runs two seconds of serial ingest that are not counted (warm-up).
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
import threading
import time
import urllib.request
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from bench_site import add_recording_trials, fresh_postgres_database, seed_trainee
from sqlalchemy import update
from websockets.sync.client import connect

from forceskill.bridge import BatchBuffer
from forceskill.instrument.emulator import EmulatorOptions, RunningEmulator, run_emulator
from forceskill.instrument.reader import Sample, ScalpelReader
from forceskill.services.broker import redis_client
from forceskill.services.ingest.live import LiveHub
from forceskill.services.ingest.pipeline import StreamPipeline
from forceskill.services.ingest.serial import sample_row
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import Trial

OURS = Path(__file__).resolve().parents[1] / "backend"
REDIS = os.environ.get("FORCESKILL_BENCH_REDIS_URL", "redis://127.0.0.1:6379/0")
SECRET = "live-latency-benchmark-" + "x" * 32
GOAL_P99_MS = 15.0
PTY_PORTS = "/dev/pts/*"
"""The emulator's pseudo-terminals, which the servers do not offer as serial ports by default."""


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class Server:
    """A ``forceskill serve`` subprocess of the tree ``backend`` on ``env``'s database."""

    def __init__(self, backend: Path, env: dict[str, str], log: Path) -> None:
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.backend = backend
        full = {**os.environ, **env, "PYTHONPATH": str(backend)}
        full |= {"FORCESKILL_SECRET_KEY": SECRET, "FORCESKILL_SERIAL_PORTS": PTY_PORTS}
        with log.open("wb") as out:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "forceskill.cli", "serve", "--port", str(self.port)],
                env=full, stdout=out, stderr=out,
            )  # fmt: skip

    def wait_ready(self) -> None:
        deadline = time.monotonic() + 180
        while True:
            try:
                with urllib.request.urlopen(f"{self.url}/api/v1/health", timeout=2):
                    return
            except OSError:
                if time.monotonic() > deadline or self.process.poll() is not None:
                    raise RuntimeError(f"the server on {self.port} did not start") from None
                time.sleep(0.2)

    def post(self, path: str, token: str, body: dict[str, Any] | None = None) -> Any:
        request = urllib.request.Request(
            f"{self.url}{path}",
            data=json.dumps(body or {}).encode(),
            method="POST",
            headers={"Authorization": f"Bearer {token}", "Content-Type": "application/json"},
        )
        with urllib.request.urlopen(request, timeout=30) as response:
            return json.load(response)

    def close(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(10)


@dataclass
class Site:
    """A database with a trainee, a token, and a trial maker whose trials record at ``rate``."""

    url: str
    rate: float
    token: str = ""
    subject_id: int = 0
    attempts: int = 0

    def __post_init__(self) -> None:
        self.engine = make_engine(self.url)
        self.db = make_session_factory(self.engine)
        with self.db() as session:
            trainee = seed_trainee(session, SECRET, ["ingest", "read"])
        self.token, self.subject_id = trainee.token, trainee.subject_id

    def new_trial(self) -> int:
        self.attempts += 1
        attempt = range(self.attempts, self.attempts + 1)
        with self.db() as session:
            (trial_id,) = add_recording_trials(session, self.subject_id, attempt)
            rate = update(Trial).where(Trial.id == trial_id).values(sample_rate_hz=self.rate)
            session.execute(rate)
            session.commit()
        return trial_id


class LiveClient(threading.Thread):
    """A live socket: the receipt time and device time of every sample it is sent."""

    def __init__(self, server: Server, trial_id: int, token: str) -> None:
        super().__init__(daemon=True)
        self.url = f"ws://127.0.0.1:{server.port}/api/v1/live/trials/{trial_id}"
        self.token = token
        self.received: list[float] = []
        self.device_s: list[float] = []
        self.by_seq: dict[int, float] = {}
        self.ready = threading.Event()
        self.stop = threading.Event()

    def run(self) -> None:
        headers = {"Authorization": f"Bearer {self.token}"}
        with connect(self.url, additional_headers=headers) as live:
            assert json.loads(live.recv(timeout=60))["type"] == "hello"
            self.ready.set()
            while not self.stop.is_set():
                try:
                    message = json.loads(live.recv(timeout=0.5))
                except TimeoutError:
                    continue
                now = time.monotonic()
                if message["type"] == "samples":
                    self.received += [now] * len(message["t"])
                    self.device_s += message["t"]
                    for seq in message["seq"]:
                        self.by_seq.setdefault(seq, now)

    def finish(self) -> None:
        self.stop.set()
        self.join(10)


def latencies_ms(t0: float, clients: list[LiveClient]) -> list[np.ndarray]:
    """Each client's sample latencies (ms) against one start (``t0`` or the earliest arrival
    minus device time, whichever is earlier); the first message of each is left out (its
    samples may predate the socket)."""
    arrays = [
        (np.asarray(c.received[1:]), np.asarray(c.device_s[1:])) for c in clients if c.received
    ]
    start = min([t0, *(float(np.min(r - d)) for r, d in arrays if r.size)])
    return [(r - (start + d)) * 1e3 for r, d in arrays]


@contextmanager
def emulator(rate: float) -> Iterator[tuple[RunningEmulator, float]]:
    """A 1-kHz (``rate``) emulator streaming a long synthetic trial, and its start time."""
    with run_emulator(EmulatorOptions(rate_hz=int(rate), incisions=200)) as emu:
        yield emu, time.monotonic()


def watch(servers: list[Server], trial_id: int, token: str) -> list[LiveClient]:
    clients = [LiveClient(server, trial_id, token) for server in servers]
    for client in clients:
        client.start()
    for client in clients:
        if not client.ready.wait(60):
            raise RuntimeError("a live socket did not open")
    return clients


def serial_path(
    site: Site, ingest: Server, watchers: list[Server], seconds: float
) -> list[np.ndarray]:
    """The server ``ingest`` reads the emulator; clients on ``watchers``."""
    trial_id = site.new_trial()
    clients = watch(watchers, trial_id, site.token)
    with emulator(site.rate) as (emu, t0):
        session = ingest.post(
            "/api/v1/ingest/sessions", site.token, {"trial_id": trial_id, "port": emu.path}
        )
        time.sleep(seconds)
        ingest.post(f"/api/v1/ingest/sessions/{session['id']}/stop", site.token)
    for client in clients:
        client.finish()
    return latencies_ms(t0, clients)


def bridge_path(
    site: Site, ingest: Server, watchers: list[Server], seconds: float
) -> list[np.ndarray]:
    """``forceskill bridge`` (of the ingest server's tree) streams the emulator to ``ingest``."""
    trial_id = site.new_trial()
    clients = watch(watchers, trial_id, site.token)
    with emulator(site.rate) as (emu, t0):
        bridge = subprocess.Popen(
            [sys.executable, "-m", "forceskill.cli", "bridge", "--port", emu.path,
             "--server", ingest.url, "--token", site.token, "--trial", str(trial_id),
             "--rate", str(site.rate), "--duration", str(seconds)],
            env={**os.environ, "PYTHONPATH": str(ingest.backend)},
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        bridge.wait(seconds + 60)
    time.sleep(0.5)  # the last batch's live push
    for client in clients:
        client.finish()
    return latencies_ms(t0, clients)


# -- the stages, measured in this process with the product's own parts -----------------------


@dataclass
class Stages:
    """Per-sample durations (ms) of each stage of the floor run."""

    read: list[float] = field(default_factory=list)
    decode: list[float] = field(default_factory=list)
    calibrate: list[float] = field(default_factory=list)
    publish: list[float] = field(default_factory=list)
    batch: list[float] = field(default_factory=list)


def _pipeline(rate: float, hub: LiveHub) -> StreamPipeline:
    """A stream pipeline with the nominal calibration, as a new serial stream gets it."""
    stream = SimpleNamespace(
        id=1, stream_id="bench", settings={}, incision_offset=0,
        sensitivity_counts_per_n=3752.0, offset_counts=0.0,
    )  # fmt: skip
    trial = SimpleNamespace(id=1, sample_rate_hz=rate, reference_force_n=10.0)
    return StreamPipeline(stream, trial, hub)  # type: ignore[arg-type]


class _HubClock:
    """A hub subscription on its own event loop: when each sample left the hub's queue."""

    def __init__(self) -> None:
        self.hub = LiveHub()
        self.out: dict[int, float] = {}
        self.loop = asyncio.new_event_loop()
        ready = threading.Event()
        self.thread = threading.Thread(target=self._run, args=(ready,), daemon=True)
        self.thread.start()
        ready.wait(10)

    def _run(self, ready: threading.Event) -> None:
        asyncio.set_event_loop(self.loop)

        async def consume() -> None:
            subscription = self.hub.subscribe(1)
            ready.set()
            while True:
                message = await subscription.get()
                now = time.monotonic()
                for seq in message.get("seq", ()):
                    self.out.setdefault(seq, now)

        task = self.loop.create_task(consume())
        self.loop.run_forever()
        task.cancel()
        self.loop.run_until_complete(asyncio.gather(task, return_exceptions=True))
        self.loop.close()

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)


def floor_and_stages(rate: float, seconds: float) -> tuple[np.ndarray, Stages]:
    """This process reads an emulator (the floor: sensor -> host); the stages are timed on the
    way, each sample going through a pipeline, a hub and a bridge's batch buffer."""
    stages, clock = Stages(), _HubClock()
    pipeline = _pipeline(rate, clock.hub)
    buffer = BatchBuffer(batch_samples=250, max_delay_s=0.01, max_buffered_samples=10**6)
    published: dict[int, float] = {}
    read_s: list[tuple[float, float]] = []
    host_of: dict[int, float] = {}
    with emulator(rate) as (emu, t0):
        reader = ScalpelReader(emu.path, nominal_rate_hz=rate)
        reader.open()
        deadline = time.monotonic() + seconds
        try:
            while time.monotonic() < deadline:
                events = reader.poll(0.02)
                decoded = time.monotonic()
                samples = [e for e in events if isinstance(e, Sample)]
                rows = [sample_row(s) for s in samples]
                for s in samples:
                    read_s.append((s.host_time, s.device_time_us / 1e6))
                    stages.decode.append((decoded - s.host_time) * 1e3)
                    host_of[s.seq] = s.host_time
                before = time.monotonic()
                pipeline.hub = None
                pipeline.feed_rows(rows)
                calibrated = time.monotonic()
                stages.calibrate += [(calibrated - before) * 1e3] * len(rows)
                pipeline.take_pending()
                if rows:
                    t = [r[1] / 1e6 for r in rows]
                    clock.hub.publish_samples(1, [r[0] for r in rows], t, [0.0] * len(rows))
                    published.update(dict.fromkeys((r[0] for r in rows), time.monotonic()))
                buffer.add(rows, [], time.monotonic())
                buffer.seal_due(time.monotonic())
                now = time.monotonic()
                for batch in buffer.unacked():  # sealed now: the bridge sends it now
                    buffer.ack(batch.first_seq, False)
                    stages.batch += [(now - host_of.pop(row[0])) * 1e3 for row in batch.rows]
        finally:
            reader.close()
    time.sleep(0.2)
    clock.close()
    stages.publish = [(clock.out[s] - t) * 1e3 for s, t in published.items() if s in clock.out]
    host, device = np.asarray(read_s).T
    start = min(t0, float(np.min(host - device)))
    floor = (host - (start + device)) * 1e3
    stages.read = floor.tolist()
    return floor, stages


def store_and_ack_ms(server: Server, site: Site, rate: float, seconds: float) -> np.ndarray:
    """Send-to-ack time of bridge batches of ``rate / 100`` samples sent 100 times a second."""
    trial_id, per_batch = site.new_trial(), max(1, int(rate // 100))
    url = f"ws://127.0.0.1:{server.port}/api/v1/ingest/bridge"
    acked: list[float] = []
    headers = {"Authorization": f"Bearer {site.token}"}
    stream = f"ack-{uuid.uuid4().hex[:8]}"
    with connect(url, additional_headers=headers) as bridge:
        start = time.monotonic()
        for n in range(int(seconds * 100)):
            time.sleep(max(0.0, start + n / 100 - time.monotonic()))
            first = n * per_batch
            rows = [[s, int(s * 1e6 / rate), 10_000_000 + s % 7, 5_000_000, 0]
                    for s in range(first, first + per_batch)]  # fmt: skip
            batch = {"stream_id": stream, "trial_id": trial_id, "first_seq": first,
                     "samples": rows}  # fmt: skip
            sent = time.monotonic()
            bridge.send(json.dumps(batch))
            if json.loads(bridge.recv(timeout=60))["type"] != "ack":
                raise RuntimeError("a batch was not acknowledged")
            acked.append((time.monotonic() - sent) * 1e3)
    return np.asarray(acked)


# -- report ---------------------------------------------------------------------------------


def pct(values: Any) -> tuple[float, float]:
    array = np.asarray(values, dtype=float)
    if not array.size:
        return float("nan"), float("nan")
    p50, p99 = np.percentile(array, [50, 99])
    return float(p50), float(p99)


def line(name: str, values: Any, extra: str = "") -> None:
    p50, p99 = pct(values)
    n = np.asarray(values).size
    print(f"  {name:40s} n={n:6d}  p50 {p50:6.1f} ms  p99 {p99:6.1f} ms{extra}")


def verdict(p99: float) -> str:
    met = "met" if p99 <= GOAL_P99_MS else "NOT met"
    return f"  goal p99 <= {GOAL_P99_MS:g} ms: {met} (x{p99 / GOAL_P99_MS:.2f})"


def breakdown(total: np.ndarray, parts: list[tuple[str, Any]]) -> None:
    medians = []
    cells = []
    for name, values in parts:
        p50, p99 = pct(values)
        medians.append(p50)
        cells.append(f"{name} {p50:.1f}/{p99:.1f}")
    rest = pct(total)[0] - sum(medians)
    print(f"      where (p50/p99 ms): {', '.join(cells)}, rest (p50) {rest:.1f}")


def run(args: argparse.Namespace) -> None:
    trees = [("ours", OURS)] + (
        [("baseline", Path(args.baseline_backend).resolve())] if args.baseline_backend else []
    )
    folder = Path(tempfile.mkdtemp(prefix="live-latency-"))
    rate, seconds = args.rate, args.seconds
    print(f"live latency, sensor -> live WebSocket client, {rate:g} Hz, {seconds:g} s a path")
    print(f"(this machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f})")
    floor, stages = floor_and_stages(rate, seconds)
    line("floor: this process reads the pty", floor)
    results: dict[str, dict[str, np.ndarray]] = {name: {} for name, _ in trees}
    acks: dict[str, np.ndarray] = {}
    fanout: dict[str, np.ndarray] = {}
    redis = redis_client(REDIS)
    with fresh_postgres_database() as pg_url:
        sites = {"sqlite": Site(_sqlite(folder), rate), "pg": Site(pg_url, rate)}
        for name, backend in trees:
            prefix = f"bench-{uuid.uuid4().hex[:12]}"
            embedded_env = {"FORCESKILL_DATABASE_URL": sites["sqlite"].url}
            embedded = Server(backend, embedded_env, folder / f"{name}-e.log")
            scale = {"FORCESKILL_DATABASE_URL": pg_url, "FORCESKILL_BROKER_URL": REDIS,
                     "FORCESKILL_BROKER_PREFIX": prefix}  # fmt: skip
            p = Server(backend, scale, folder / f"{name}-p.log")
            q = Server(backend, scale, folder / f"{name}-q.log")
            try:
                for server in (embedded, p, q):
                    server.wait_ready()
                time.sleep(2.0)  # the subscribers listen
                for site, server in ((sites["sqlite"], embedded), (sites["pg"], p)):
                    serial_path(site, server, [server], 2.0)  # warm-up, not counted
                got = results[name]
                (got["serial"],) = serial_path(sites["sqlite"], embedded, [embedded], seconds)
                (got["bridge"],) = bridge_path(sites["sqlite"], embedded, [embedded], seconds)
                for kind, path in (("serial", serial_path), ("bridge", bridge_path)):
                    on_p, on_q = path(sites["pg"], p, [p, q], seconds)
                    got[f"redis {kind}"], got[f"redis {kind} (client on P)"] = on_q, on_p
                acks[name] = store_and_ack_ms(embedded, sites["sqlite"], rate, min(seconds, 4))
                fanout[name] = got["redis serial"].mean() - got["redis serial (client on P)"].mean()
            finally:
                for server in (embedded, p, q):
                    server.close()
                for key in redis.scan_iter(match=f"{prefix}*"):
                    redis.delete(key)
        for site in sites.values():
            site.engine.dispose()
    redis.close()
    for name, _ in trees:
        print(f"{name} ({dict(trees)[name]})")
        got = results[name]
        for path, values in got.items():
            p99 = pct(values)[1]
            ratio = ""
            if name == "ours" and "baseline" in results and path in results["baseline"]:
                base = pct(results["baseline"][path])[1]
                ratio = f"  vs baseline p99 {base:.1f} ms: x{p99 / base:.2f}"
            line(path, values, (verdict(p99) if "client on P" not in path else "") + ratio)
            common = [("read", stages.read), ("decode", stages.decode),
                      ("calibrate", stages.calibrate), ("publish", stages.publish)]  # fmt: skip
            if name != "ours" or "client on P" in path:
                continue
            if "bridge" in path:
                common += [("bridge batch", stages.batch), ("store + ack", acks[name])]
            breakdown(values, common)
        line("store + ack (commit-then-ack)", acks[name])
        print(f"  fan-out through Redis adds {fanout[name]:.1f} ms on average (Q - P)")
    worst = max(pct(v)[1] for k, v in results["ours"].items() if "client on P" not in k)
    met = "met" if worst <= GOAL_P99_MS else "NOT met"
    print(
        f"goal: live p99 <= {GOAL_P99_MS:g} ms on every path: {met} (worst p99 {worst:.1f} ms;"
        f" floor p99 {pct(floor)[1]:.1f} ms)"
    )


def _sqlite(folder: Path) -> str:
    url = f"sqlite:///{folder / 'live.db'}"
    upgrade(url)
    return url


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="length of each path's run")
    parser.add_argument("--rate", type=float, default=1000.0, help="emulator rate, Hz (1-2000)")
    parser.add_argument(
        "--baseline-backend", help="another checkout's backend folder, measured in the same run"
    )
    run(parser.parse_args())


if __name__ == "__main__":
    main()
