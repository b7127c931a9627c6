"""Heavy reads against light ones (issue 21 row 9): `/auth/me` latency alone and while 5 cohort
figures run, against a real server process, as ratios against the same run's baseline.

Run: ``python3 benchmarks/heavy_reads.py [--probes 1000] [--rounds 4] [--heavy 5]
[--synthetic 0]``; the server takes its settings from the environment (``FORCESKILL_HEAVY_READS``).

A fresh SQLite file gets the 18-trial reference cohort, imported and fitted (and
``--synthetic`` more fitted trials from `tests.synthetic_cohort`), and an admin with a read
token; ``forceskill serve`` runs on it in a session of its own (its own CPU share, as a
separately run service). Then, over keep-alive connections:

1. the first cohort figure (which may start a worker process), then the heavy routes' times
   alone (median of 3 after a warm-up): cohort figures, cohort analytics, a trial's report, a
   subject's report;
2. ``--rounds`` times: ``--probes / --rounds`` sequential ``GET /api/v1/auth/me`` while
   ``--heavy`` clients each ask ``GET /api/v1/figures/cohort`` back to back (a refusal is
   counted and retried after its ``Retry-After``), with as many probes alone around it (half
   before, half after), so a change of the machine's load weighs on both alike.

Printed: p50 and p99 of the probes alone and under load, their ratios (goal: p99 within 2x),
and the cohort figures' times under load with their statuses. The load generator runs on the
same machine; times depend on it and its load (the 1-minute load average is printed).
"""

from __future__ import annotations

import argparse
import http.client
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the synthetic cohort generator lives with the tests

from sqlalchemy import select  # noqa: E402
from tests.synthetic_cohort import add_synthetic_cohort  # noqa: E402

from forceskill.services.accounts import users  # noqa: E402
from forceskill.services.accounts.access import ROLE_SCOPES, Principal  # noqa: E402
from forceskill.services.accounts.security import hash_password  # noqa: E402
from forceskill.services.assessment.fitting import fit_unfitted  # noqa: E402
from forceskill.services.assessment.reference_cohort import import_reference  # noqa: E402
from forceskill.storage.engine import make_engine, make_session_factory, transaction  # noqa: E402
from forceskill.storage.migrate import upgrade  # noqa: E402
from forceskill.storage.models import Trial, User, UserRole  # noqa: E402

SECRET = "benchmark-secret-" + "x" * 32
FIGURES = "/api/v1/figures/cohort"
LIGHT = "/api/v1/auth/me"
GOAL_P99_RATIO = 2.0


def seed(url: str, synthetic: int) -> tuple[str, int, int]:
    """The reference cohort fitted, `synthetic` more trials and an admin's read token;
    returns (token, a reference trial id, its subject id)."""
    engine = make_engine(url)
    with transaction(make_session_factory(engine)) as session:
        import_reference(session, None, reference_force_n=10.0)
        fit_unfitted(session)
        if synthetic:
            add_synthetic_cohort(session, synthetic, name="Synthetic", seed=synthetic)
        admin = User(
            email="bench@heavy.local",
            display_name="bench",
            role=UserRole.ADMIN,
            password_hash=hash_password("benchmark password 1"),
        )
        session.add(admin)
        session.flush()
        principal = Principal(user=admin, scopes=ROLE_SCOPES[UserRole.ADMIN], via="session")
        token = users.create_token(session, SECRET, principal, name="bench", scopes=["read"])
        trial = session.scalars(select(Trial).where(Trial.label == "B")).one()
        result = token.token, trial.id, trial.subject_id
    engine.dispose()
    return result


@contextmanager
def server(database: Path, folder: Path) -> Iterator[int]:
    """``forceskill serve`` on the database in a session of its own; yields its port."""
    port = free_port()
    with (folder / "server.log").open("wb") as log:
        process = subprocess.Popen(
            [sys.executable, "-m", "forceskill.cli", "serve", "--database", str(database),
             "--port", str(port)],
            env={**os.environ, "FORCESKILL_SECRET_KEY": SECRET},
            stdout=log,
            stderr=log,
            start_new_session=True,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                status, _, _ = Client(port, "").get("/api/v1/health")
                if status == 200:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline or process.poll() is not None:
                raise RuntimeError(f"the server did not start; see {folder / 'server.log'}")
            time.sleep(0.2)
        yield port
    finally:
        process.terminate()
        process.wait(60)


def free_port() -> int:
    """A port nobody listens on now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class Client:
    """One keep-alive connection to the server, sending the bearer token."""

    def __init__(self, port: int, token: str) -> None:
        self.connection = http.client.HTTPConnection("127.0.0.1", port, timeout=300)
        self.headers = {"Authorization": f"Bearer {token}"} if token else {}

    def get(self, path: str) -> tuple[int, float, str | None]:
        """(status, seconds, Retry-After) of one GET, its body read in full."""
        start = time.perf_counter()
        self.connection.request("GET", path, headers=self.headers)
        response = self.connection.getresponse()
        response.read()
        return response.status, time.perf_counter() - start, response.getheader("Retry-After")

    def ok(self, path: str) -> float:
        status, seconds, _ = self.get(path)
        if status != 200:
            raise RuntimeError(f"GET {path}: {status}")
        return seconds


def probes(port: int, token: str, n: int) -> list[float]:
    """`n` sequential light requests on a new connection (after one untimed), their times."""
    client = Client(port, token)
    client.ok(LIGHT)
    return [client.ok(LIGHT) for _ in range(n)]


def percentile(values: list[float], q: float) -> float:
    """The `q` quantile (0..1) of `values`, linear between order statistics."""
    return statistics.quantiles(values, n=100, method="inclusive")[round(q * 100) - 1]


def under_load(port: int, token: str, n_probes: int, n_heavy: int) -> tuple[list[float], list]:
    """Probes while `n_heavy` clients ask for cohort figures back to back; returns the probe
    times and each heavy answer (status, seconds)."""
    stop = threading.Event()
    answers: list[tuple[int, float]] = []
    started = threading.Barrier(n_heavy + 1)

    def heavy() -> None:
        client = Client(port, token)
        started.wait()
        while not stop.is_set():
            status, seconds, retry_after = client.get(FIGURES)
            answers.append((status, seconds))
            if status != 200:
                stop.wait(float(retry_after or 1))

    threads = [threading.Thread(target=heavy) for _ in range(n_heavy)]
    for thread in threads:
        thread.start()
    started.wait()
    time.sleep(0.5)  # let every heavy request reach the server before the first probe
    try:
        times = probes(port, token, n_probes)
    finally:
        stop.set()
        for thread in threads:
            thread.join()
    return times, answers


def main() -> None:
    """Parse the flags, build the site, measure, print."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--probes", type=int, default=1000)
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--heavy", type=int, default=5)
    parser.add_argument("--synthetic", type=int, default=0)
    args = parser.parse_args()
    if not 20 <= args.probes <= 10_000 or not 1 <= args.heavy <= 32:
        parser.error("probes must be 20-10,000 and heavy 1-32")
    if not 1 <= args.rounds <= args.probes // 20:
        parser.error("rounds must be 1 to a twentieth of the probes")
    folder = Path(tempfile.mkdtemp(prefix="heavy-reads-"))
    database = folder / "heavy.db"
    upgrade(f"sqlite:///{database}")
    token, trial_id, subject_id = seed(f"sqlite:///{database}", args.synthetic)
    with server(database, folder) as port:
        client = Client(port, token)
        print(f"site: {18 + args.synthetic} fitted trials on SQLite; load {os.getloadavg()[0]:.2f}")
        print(f"  {FIGURES:<32} first: {client.ok(FIGURES) * 1000:8.1f} ms")
        for path in (
            FIGURES,
            "/api/v1/analytics/cohort",
            f"/api/v1/figures/trials/{trial_id}",
            f"/api/v1/figures/subjects/{subject_id}",
            LIGHT,
        ):
            client.ok(path)
            alone = statistics.median(client.ok(path) for _ in range(3))
            print(f"  {path:<32} alone: {alone * 1000:8.1f} ms")
        baseline, loaded, answers = [], [], []
        per_round = args.probes // args.rounds
        for _ in range(args.rounds):
            baseline += probes(port, token, per_round // 2)
            times, heavy = under_load(port, token, per_round, args.heavy)
            loaded += times
            answers += heavy
            baseline += probes(port, token, per_round - per_round // 2)
        load = os.getloadavg()[0]
    statuses = Counter(status for status, _ in answers)
    served = [seconds for status, seconds in answers if status == 200]
    print(f"{args.heavy} parallel cohort figures: {dict(statuses)}; served in "
          f"median {statistics.median(served):.2f} s, max {max(served):.2f} s" if served else
          f"{args.heavy} parallel cohort figures: {dict(statuses)}, none served")  # fmt: skip
    for name, q in (("p50", 0.5), ("p99", 0.99)):
        alone, busy = percentile(baseline, q), percentile(loaded, q)
        met = "met" if busy / alone <= GOAL_P99_RATIO else "NOT met"
        goal = f"  (goal <= {GOAL_P99_RATIO:g}x: {met})"
        print(
            f"  {LIGHT} {name}: alone {alone * 1000:7.1f} ms, with {args.heavy} cohort figures "
            f"{busy * 1000:7.1f} ms, ratio {busy / alone:6.2f}x{goal if name == 'p99' else ''}"
        )
    print(f"  {len(baseline)} probes alone, {len(loaded)} under load; load average now {load:.2f}")


if __name__ == "__main__":
    main()
