"""Live latency across two server processes (issue 13): Redis fan-out against in-process delivery.

Run: ``python3 benchmarks/scale_live.py [--seconds 20] [--rate 30]``; ``benchmarks/scale.py``
calls :func:`measure_live_latency` and prints its dict with the other scale-out numbers.

Two ``forceskill serve`` processes, A and B, run on one fresh PostgreSQL database with one
fresh Redis prefix (``FORCESKILL_BROKER_URL``). One live WebSocket client watches the trial on
A (the in-process baseline: A's hub delivers to it directly) and one on B (A's hub relays
through Redis pub/sub to B's subscriber, which delivers to B's hub). A bridge socket sends one
sample per batch to A at ``rate`` Hz. Latency of a sample = its receipt on a live socket - the
moment this script sent the batch holding it (both on this process's monotonic clock), so it
includes A's commit-then-ack (also reported alone: send -> ack) and its ingest processing, the
same for both clients; the difference between the two is what the fan-out adds, also reported
sample by sample (receipt on B - receipt on A). Reported: p50, p99 and the largest latency of
each client, the p99 ratio B / A, and samples a client never received; the goal is
p99 <= 100 ms on B at 30 Hz. Needs PostgreSQL at 127.0.0.1:5432 and Redis at 127.0.0.1:6379.

Why its numbers differ from ``benchmarks/ingest.py``'s (issue 28): it times from when this
script sent a one-sample batch, so it counts the commit-then-ack and the analysis but neither a
sensor nor a bridge's batching, and it waits for each ack before sending the next batch. The
sensor-to-browser latency of every path, with one method, is ``benchmarks/live_latency.py``;
this script stays for what it isolates: what the fan-out adds (B - A, sample by sample).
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
import uuid
from pathlib import Path
from typing import Any

import numpy as np
from bench_site import add_recording_trials, fresh_postgres_database, seed_trainee
from websockets.sync.client import connect

from forceskill.services.broker import redis_client
from forceskill.services.broker.live import encode_envelope, live_channel
from forceskill.storage.engine import make_engine, make_session_factory

REDIS = os.environ.get("FORCESKILL_BENCH_REDIS_URL", "redis://127.0.0.1:6379/0")
SECRET = "scale-live-benchmark-" + "x" * 32
GOAL_P99_MS = 100.0


def _seed(url: str) -> tuple[int, str]:
    """A trainee's recording trial (30 Hz) and an ingest + read token for it."""
    engine = make_engine(url)
    with make_session_factory(engine)() as session:
        trainee = seed_trainee(session, SECRET, ["ingest", "read"])
        trial_id = add_recording_trials(session, trainee.subject_id, range(1, 2))[0]
    engine.dispose()
    return trial_id, trainee.token


def _serve(url: str, prefix: str, log: Path) -> tuple[subprocess.Popen[bytes], int]:
    """A `forceskill serve` process on the shared database and broker, and its port."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    env = {
        **os.environ,
        "FORCESKILL_SECRET_KEY": SECRET,
        "FORCESKILL_DATABASE_URL": url,
        "FORCESKILL_BROKER_URL": REDIS,
        "FORCESKILL_BROKER_PREFIX": prefix,
    }
    with log.open("wb") as out:
        process = subprocess.Popen(
            [sys.executable, "-m", "forceskill.cli", "serve", "--port", str(port)],
            env=env, stdout=out, stderr=out,
        )  # fmt: skip
    return process, port


def _wait_ready(port: int, process: subprocess.Popen[bytes]) -> None:
    """Wait until the server on ``port`` answers its health route."""
    deadline = time.monotonic() + 180
    while True:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/health", timeout=2):
                return
        except OSError:
            if time.monotonic() > deadline or process.poll() is not None:
                raise RuntimeError(f"a server did not start (port {port})") from None
            time.sleep(0.2)


class LiveClient(threading.Thread):
    """A live socket on one server, recording when each sample's message arrived."""

    def __init__(self, port: int, trial_id: int, token: str) -> None:
        super().__init__(daemon=True)
        self.url = f"ws://127.0.0.1:{port}/api/v1/live/trials/{trial_id}"
        self.headers = {"Authorization": f"Bearer {token}"}
        self.arrivals: dict[int, float] = {}
        self.probed = threading.Event()
        self.stop = threading.Event()

    def run(self) -> None:
        """Receive until stopped, noting the arrival time of every sample."""
        with connect(self.url, additional_headers=self.headers) as live:
            assert json.loads(live.recv(timeout=60))["type"] == "hello"
            while not self.stop.is_set():
                try:
                    message = json.loads(live.recv(timeout=0.5))
                except TimeoutError:
                    continue
                now = time.monotonic()
                if message["type"] == "probe":
                    self.probed.set()
                elif message["type"] == "samples":
                    for seq in message["seq"]:
                        self.arrivals.setdefault(seq, now)


def _percentiles(values_ms: np.ndarray) -> dict[str, float]:
    """p50, p99 and the largest of ``values_ms``."""
    return {
        "p50_ms": float(np.percentile(values_ms, 50)),
        "p99_ms": float(np.percentile(values_ms, 99)),
        "max_ms": float(values_ms.max()),
    }


def _summary(sent: dict[int, float], arrivals: dict[int, float]) -> dict[str, Any]:
    """Latency percentiles of one client, and how many samples it received and missed."""
    latencies = np.array([arrivals[s] - t for s, t in sent.items() if s in arrivals]) * 1000.0
    return {
        **_percentiles(latencies),
        "received": int(latencies.size),
        "missing": len(sent) - int(latencies.size),
    }


def _stream(
    port: int, trial_id: int, token: str, seconds: float, rate: float
) -> tuple[dict[int, float], np.ndarray]:
    """Send one-sample batches to A at ``rate`` Hz for ``seconds``: the send time of each seq,
    and each batch's time to its acknowledgement (stored: commit-then-ack) in ms."""
    sent: dict[int, float] = {}
    acked: list[float] = []
    url = f"ws://127.0.0.1:{port}/api/v1/ingest/bridge"
    with connect(url, additional_headers={"Authorization": f"Bearer {token}"}) as bridge:
        start = time.monotonic()
        for seq in range(int(seconds * rate)):
            time.sleep(max(0.0, start + seq / rate - time.monotonic()))
            batch = {
                "stream_id": "scale-live",
                "trial_id": trial_id,
                "first_seq": seq,
                "samples": [[seq, int(seq * 1e6 / rate), 10_000_000 + seq % 7, 5_000_000, 0]],
            }
            sent[seq] = time.monotonic()
            bridge.send(json.dumps(batch))
            if json.loads(bridge.recv(timeout=60))["type"] != "ack":
                raise RuntimeError("a batch was not acknowledged")
            acked.append((time.monotonic() - sent[seq]) * 1000.0)
    return sent, np.array(acked)


def measure_live_latency(seconds: float = 20.0, rate: float = 30.0) -> dict[str, Any]:
    """Live latency on B (through Redis) and on A (in process) in one run; see the docstring."""
    with fresh_postgres_database() as url:
        return _measure(url, seconds, rate)


def _measure(url: str, seconds: float, rate: float) -> dict[str, Any]:
    """:func:`measure_live_latency` on the fresh database ``url``."""
    prefix = f"bench-{uuid.uuid4().hex[:12]}"
    client = redis_client(REDIS)
    folder = Path(tempfile.mkdtemp(prefix="scale-live-"))
    servers = []
    try:
        trial_id, token = _seed(url)
        servers = [_serve(url, prefix, folder / f"{name}.log") for name in ("a", "b")]
        for process, port in servers:
            _wait_ready(port, process)
        (_, port_a), (_, port_b) = servers
        on_a, on_b = LiveClient(port_a, trial_id, token), LiveClient(port_b, trial_id, token)
        for live in (on_a, on_b):
            live.start()
        deadline, n = time.monotonic() + 60, 0
        while not (on_a.probed.is_set() and on_b.probed.is_set()):  # both subscribers listen
            if time.monotonic() > deadline:
                raise RuntimeError("a server's broker subscriber never delivered the probe")
            n += 1
            probe = encode_envelope("probe", n, trial_id, {"event": {"type": "probe"}})
            client.publish(live_channel(prefix, trial_id), probe)
            time.sleep(0.2)
        sent, acked = _stream(port_a, trial_id, token, seconds, rate)
        last = max(sent)
        deadline = time.monotonic() + 30
        while (
            last not in on_a.arrivals or last not in on_b.arrivals
        ) and time.monotonic() < deadline:
            time.sleep(0.05)
        for live in (on_a, on_b):
            live.stop.set()
            live.join(5)
        across, local = _summary(sent, on_b.arrivals), _summary(sent, on_a.arrivals)
        both = [s for s in sent if s in on_a.arrivals and s in on_b.arrivals]
        added = np.array([on_b.arrivals[s] - on_a.arrivals[s] for s in both]) * 1000.0
        return {
            "rate_hz": rate,
            "samples_sent": len(sent),
            "ack": _percentiles(acked),
            "cross_process": across,
            "in_process": local,
            "added_by_fan_out": _percentiles(added),
            "p99_ratio_cross_over_in_process": across["p99_ms"] / local["p99_ms"],
            "goal_p99_ms": GOAL_P99_MS,
            "goal_met": across["p99_ms"] <= GOAL_P99_MS,
        }
    finally:
        for process, _ in servers:
            process.terminate()
            process.wait(60)
        for pattern in (f"{prefix}:*", f"{prefix}-jobs:*"):  # live, limiter; Dramatiq's queues
            for key in client.scan_iter(match=pattern):
                client.delete(key)
        client.close()


def main() -> None:
    """Run the measurement and print its dict and a one-line summary."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--rate", type=float, default=30.0)
    args = parser.parse_args()
    result = measure_live_latency(args.seconds, args.rate)
    print(json.dumps(result, indent=2))
    across, local = result["cross_process"], result["in_process"]
    ratio = result["p99_ratio_cross_over_in_process"]
    print(
        f"live latency at {result['rate_hz']:g} Hz: p99 {across['p99_ms']:.1f} ms across "
        f"processes vs {local['p99_ms']:.1f} ms in process (x{ratio:.2f}); "
        f"goal p99 <= {GOAL_P99_MS:g} ms: {'met' if result['goal_met'] else 'NOT met'}"
    )


if __name__ == "__main__":
    main()
