"""Bridge batches reaching several server processes on one real PostgreSQL database: each sample
is stored once (the stream row locked while a batch is stored, the unique (stream, first_seq)
and one retry), and one process at a time analyses a stream (its lease), another taking over
when the holder dies. Two registries on two engines stand for two server processes."""

from __future__ import annotations

import os
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from datetime import timedelta

import numpy as np
import pytest
from sqlalchemy import Engine, func, select, text, update
from sqlalchemy.orm import Session, sessionmaker
from tests import factories

from forceskill.instrument.sample_block import decode_block
from forceskill.reference_data import load_trials
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.errors import InvalidInput
from forceskill.services.ingest import BatchAck, IngestRegistry, accept_batch, lease
from forceskill.services.ingest.live import LiveHub
from forceskill.storage.base import utcnow
from forceskill.storage.engine import make_engine, make_session_factory, transaction
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import Incision, ModelFit, StreamChunk, Trial, TrialStatus, UserRole
from forceskill.storage.models_ingest import IngestLease, IngestState, IngestStream

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(600)]

ADMIN_URL = os.environ.get(
    "FORCESKILL_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
)
STREAM = "bridge-failover"


@pytest.fixture(scope="module")
def database_url() -> Iterator[str]:
    """A fresh, migrated PostgreSQL database for this module, dropped afterwards."""
    import psycopg

    plain = ADMIN_URL.replace("+psycopg", "")
    try:
        admin = psycopg.connect(plain, autocommit=True, connect_timeout=3)
    except psycopg.OperationalError:
        if os.environ.get("CI"):
            pytest.fail("PostgreSQL on 127.0.0.1:5432 is required in CI")
        pytest.skip("PostgreSQL on 127.0.0.1:5432 is not reachable")
    name = f"forceskill_failover_{uuid.uuid4().hex[:10]}"
    with admin:
        admin.execute(f'CREATE DATABASE "{name}"')
        url = ADMIN_URL.rsplit("/", 1)[0] + f"/{name}"
        upgrade(url)
        yield url
        admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(scope="module")
def engines(database_url: str) -> Iterator[tuple[Engine, Engine]]:
    """Two engines (connection pools) on the database: two server processes."""
    pair = (
        make_engine(f"{database_url}?application_name=process-a"),
        make_engine(f"{database_url}?application_name=process-b"),
    )
    yield pair
    for engine in pair:
        engine.dispose()


@pytest.fixture(scope="module")
def db(database_url: str) -> Iterator[sessionmaker[Session]]:
    """The test's own sessions (setting up, holding locks, checking)."""
    engine = make_engine(f"{database_url}?application_name=test")
    yield make_session_factory(engine)
    engine.dispose()


@pytest.fixture(scope="module")
def world(db: sessionmaker[Session]) -> factories.World:
    with db() as session:
        world = factories.build_world(session)
        session.commit()
        return world


@pytest.fixture(scope="module")
def principal(world: factories.World) -> Principal:
    return Principal(world.trainee, ROLE_SCOPES[UserRole.TRAINEE], "session")


@pytest.fixture
def trial_id(db: sessionmaker[Session], world: factories.World) -> int:
    """A new recording trial of the trainee's subject."""
    with db() as session:
        attempt = session.scalar(select(func.count(Trial.id))) + 10
        trial = factories.recording_trial(session, world.subject.id, f"S01-fo-{attempt}", attempt)
        session.commit()
        return trial.id


@pytest.fixture
def registries(engines: tuple[Engine, Engine]) -> Iterator[Callable[..., IngestRegistry]]:
    """Registries on alternate engines (one per simulated process), closed after the test."""
    made: list[IngestRegistry] = []

    def make(**kwargs: object) -> IngestRegistry:
        engine = engines[len(made) % 2]
        made.append(IngestRegistry(make_session_factory(engine), LiveHub(), **kwargs))
        return made[-1]

    yield make
    for registry in made:
        registry.close(timeout=120)


def reference_rows() -> list[list[int]]:
    """Raw rows (30 Hz, nominal 3,752 counts/N) replaying reference trial B at 4 N, with rests."""
    profiles = next(t for t in load_trials() if t.label == "B").profiles * 4.0
    rest = np.zeros(100)
    force = np.concatenate([rest, *(np.concatenate([p, rest]) for p in profiles)])
    rng = np.random.default_rng(0)
    active = 10_000_000 + np.rint(force * 3752.0 + rng.normal(0, 8, force.size)).astype(int)
    reference = 5_000_000 + np.rint(rng.normal(0, 8, force.size)).astype(int)
    return [
        [k, k * 33_333, int(a), int(r), 0]
        for k, (a, r) in enumerate(zip(active, reference, strict=True))
    ]


def post(
    registry: IngestRegistry, principal: Principal, trial_id: int, rows: list[list[int]]
) -> BatchAck:
    return accept_batch(
        registry, principal, stream_id=f"{STREAM}-{trial_id}", trial_id=trial_id,
        first_seq=rows[0][0], samples=rows,
    )  # fmt: skip


def stored_seqs(db: sessionmaker[Session], trial_id: int) -> list[int]:
    with db() as session:
        chunks = session.scalars(select(StreamChunk.block).where(StreamChunk.trial_id == trial_id))
        return sorted(seq for block in chunks for seq in decode_block(block).seq.tolist())


def waits_for_a_lock(db: sessionmaker[Session], process: str) -> bool:
    """Whether a session of ``process`` (its engine's application_name) waits for a lock."""
    with db() as session:
        waiting = session.scalar(
            text(
                "SELECT count(*) FROM pg_stat_activity WHERE datname = current_database() "
                "AND application_name = :name AND wait_event_type = 'Lock'"
            ),
            {"name": process},
        )
        return bool(waiting)


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def in_thread(call: Callable[[], BatchAck]) -> tuple[threading.Thread, list[object]]:
    """Run ``call`` on a thread; its result or exception lands in the returned list."""
    outcome: list[object] = []

    def run() -> None:
        try:
            outcome.append(call())
        except Exception as exc:
            outcome.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread, outcome


def hold_trial_lock(db: sessionmaker[Session], trial_id: int) -> Session:
    """A third session holding the trial row (FOR UPDATE): storing a batch of that trial then
    blocks at its first write to or reference of the trial, inside its transaction."""
    holder = db()
    holder.execute(select(Trial.id).where(Trial.id == trial_id).with_for_update())
    return holder


# -- storage ---------------------------------------------------------------------------------


def storing_only(registries: Callable[..., IngestRegistry]) -> tuple[IngestRegistry, ...]:
    """Registries of processes A and B that store batches and analyse nothing (closed), so
    only the storing transactions take locks."""
    pair = registries(), registries()
    for registry in pair:
        registry.close()
    return pair


def test_an_overlapping_batch_reaching_another_process_waits_and_is_refused(
    db, principal, trial_id, registries
) -> None:
    a, b = storing_only(registries)
    rows = reference_rows()[:300]
    assert not post(a, principal, trial_id, rows[:100]).duplicate
    holder = hold_trial_lock(db, trial_id)
    try:
        first, first_outcome = in_thread(lambda: post(a, principal, trial_id, rows[100:200]))
        wait_until(lambda: waits_for_a_lock(db, "process-a"), 60, "A blocked inside its batch")
        overlap, overlap_outcome = in_thread(lambda: post(b, principal, trial_id, rows[150:250]))
        wait_until(lambda: waits_for_a_lock(db, "process-b"), 60, "B blocked by A or the lock")
    finally:
        holder.rollback()
        holder.close()
    first.join(60)
    overlap.join(60)
    assert isinstance(first_outcome[0], BatchAck) and not first_outcome[0].duplicate
    (refused,) = overlap_outcome
    assert isinstance(refused, InvalidInput) and "does not increase" in refused.message
    assert stored_seqs(db, trial_id) == list(range(200))  # 150..199 once, 200..249 not at all
    with db() as session:
        stream = session.scalar(select(IngestStream).where(IngestStream.trial_id == trial_id))
        assert (stream.samples, stream.last_seq) == (200, 199)


def test_two_processes_storing_a_streams_first_batch_at_once_store_it_once(
    db, principal, trial_id, registries
) -> None:
    a, b = storing_only(registries)
    rows = reference_rows()[:250]
    holder = hold_trial_lock(db, trial_id)
    try:
        first, first_outcome = in_thread(lambda: post(a, principal, trial_id, rows))
        wait_until(lambda: waits_for_a_lock(db, "process-a"), 60, "A blocked creating the stream")
        second, second_outcome = in_thread(lambda: post(b, principal, trial_id, rows))
        wait_until(lambda: waits_for_a_lock(db, "process-b"), 60, "B blocked creating it too")
    finally:
        holder.rollback()
        holder.close()
    first.join(60)
    second.join(60)
    acks = first_outcome + second_outcome
    assert all(isinstance(ack, BatchAck) for ack in acks), acks
    assert sorted(ack.duplicate for ack in acks) == [False, True]
    assert stored_seqs(db, trial_id) == list(range(250))
    with db() as session:
        streams = list(
            session.scalars(select(IngestStream).where(IngestStream.trial_id == trial_id))
        )
        assert [s.samples for s in streams] == [250]
        assert session.get(IngestLease, streams[0].id) is not None


# -- analysis --------------------------------------------------------------------------------


def incisions_and_fits(db: sessionmaker[Session], trial_id: int) -> tuple[list[int], int]:
    with db() as session:
        indices = session.scalars(
            select(Incision.index).where(Incision.trial_id == trial_id).order_by(Incision.index)
        )
        fits = session.scalar(select(func.count(ModelFit.id)).where(ModelFit.trial_id == trial_id))
        return list(indices), fits


def test_two_processes_receiving_every_batch_concurrently_store_and_analyse_it_once(
    db, principal, trial_id, registries
) -> None:
    a, b = registries(), registries()
    rows = reference_rows()
    start = threading.Barrier(2)
    acks: dict[str, list[BatchAck]] = {"a": [], "b": []}

    def stream_all(name: str, registry: IngestRegistry) -> None:
        start.wait()
        for first in range(0, len(rows), 100):
            acks[name].append(post(registry, principal, trial_id, rows[first : first + 100]))

    threads = [threading.Thread(target=stream_all, args=item) for item in (("a", a), ("b", b))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(300)
    batches = len(range(0, len(rows), 100))
    assert len(acks["a"]) == len(acks["b"]) == batches
    # each batch stored by exactly one of the two processes, the other answered duplicate
    stored_by = [
        a_ack.duplicate + b_ack.duplicate for a_ack, b_ack in zip(acks["a"], acks["b"], strict=True)
    ]
    assert stored_by == [1] * batches
    assert stored_seqs(db, trial_id) == list(range(len(rows)))
    assert a.drain(300) and b.drain(300)
    a.close(timeout=300)  # waits for the fit started at completion
    b.close(timeout=300)
    indices, fits = incisions_and_fits(db, trial_id)
    assert indices == list(range(1, 13)) and fits == 1
    with db() as session:
        stream = session.scalar(select(IngestStream).where(IngestStream.trial_id == trial_id))
        assert stream.state is IngestState.COMPLETE and stream.error is None
        assert (stream.samples, stream.processed_seq) == (len(rows), len(rows) - 1)
        assert session.get(Trial, trial_id).status is TrialStatus.FITTED


def test_a_process_whose_lease_frees_after_another_wrote_resumes_from_what_was_written(
    db, principal, trial_id, registries, monkeypatch
) -> None:
    """A reads the stream, B writes more of its analysis and frees the lease, then A takes the
    lease (on PostgreSQL its take waits for B's commit, then wins): A must continue from what B
    stored, not from its own older pipeline, or it writes B's incisions a second time."""
    a, b = registries(flush_interval_s=0.0), registries(flush_interval_s=0.0)
    for registry in (a, b):
        registry.close()  # no background worker: the test runs each process's steps itself
    stream_id, rows = f"{STREAM}-{trial_id}", reference_rows()
    for start in range(0, 500, 100):
        post(a, principal, trial_id, rows[start : start + 100])
    while a._process_step(stream_id) is not None:
        pass  # A analysed and wrote 0..499 and still has that pipeline
    for start in range(500, 1000, 100):
        post(a, principal, trial_id, rows[start : start + 100])
    take = lease.take

    def b_writes_first(session: Session, stream_pk: int, owner: str, ttl_s: float) -> bool:
        if owner == a.owner:
            monkeypatch.setattr(lease, "take", take)
            while b._process_step(stream_id) is not None:
                pass  # B analyses and writes 500..999 between A's read and A's take
        return take(session, stream_pk, owner, ttl_s)

    monkeypatch.setattr(lease, "take", b_writes_first)
    assert a._process_step(stream_id) is None  # caught up: nothing of B's is written again
    indices, _ = incisions_and_fits(db, trial_id)
    assert indices == list(range(1, len(indices) + 1)) and len(indices) >= 3
    with db() as session:
        stream = session.scalar(select(IngestStream).where(IngestStream.trial_id == trial_id))
        assert stream.processed_seq == 999 and stream.error is None
        assert session.get(IngestLease, stream.id).owner is None


def test_a_dead_holders_lease_expires_and_another_process_resumes_from_the_stored_state(
    db, principal, trial_id, registries
) -> None:
    rows = reference_rows()
    half = len(rows) // 2
    first = registries()
    for start in range(0, half, 100):
        post(first, principal, trial_id, rows[start : min(start + 100, half)])
    assert first.drain(120)
    with transaction(db) as session:
        stream = session.scalar(select(IngestStream).where(IngestStream.trial_id == trial_id))
        stream_pk, processed_at_death = stream.id, stream.processed_seq
        assert processed_at_death == half - 1 and stream.incisions > 0
        # its holder dies holding the lease (taken for its next step, never renewed)
        assert lease.take(session, stream_pk, "dead-process", ttl_s=3600.0)
    first.close()
    second = registries(retry_s=0.2)
    for start in range(half, len(rows), 100):
        post(second, principal, trial_id, rows[start : start + 100])
    assert not second.drain(1.0)  # it waits for the lease: nothing is analysed twice
    with db() as session:
        stream = session.get(IngestStream, stream_pk)
        assert (stream.processed_seq, stream.last_seq) == (processed_at_death, len(rows) - 1)
    with transaction(db) as session:  # the lease's time runs out
        session.execute(
            update(IngestLease)
            .where(IngestLease.stream_pk == stream_pk)
            .values(expires_at=utcnow() - timedelta(seconds=1))
        )
    assert second.drain(120)
    second.close(timeout=300)
    indices, fits = incisions_and_fits(db, trial_id)
    assert indices == list(range(1, 13)) and fits == 1
    with db() as session:
        stream = session.scalar(select(IngestStream).where(IngestStream.trial_id == trial_id))
        assert stream.processed_seq == len(rows) - 1 and stream.error is None
        lease_row = session.get(IngestLease, stream.id)
        assert lease_row.takeovers == 1 and lease_row.owner is None  # released when caught up


def test_a_stream_left_unanalysed_by_a_dead_process_is_swept_up_without_new_batches(
    db, principal, trial_id, registries
) -> None:
    rows = reference_rows()
    stopped = registries()
    stopped.close()  # stores every batch, dies before analysing any
    for start in range(0, len(rows), 100):
        post(stopped, principal, trial_id, rows[start : start + 100])
    with transaction(db) as session:  # quiet for a lease period, its lease expired
        stream_pk = session.scalar(select(IngestStream.id).where(IngestStream.trial_id == trial_id))
        assert lease.take(session, stream_pk, "dead-process", ttl_s=0.1)
        session.execute(
            update(IngestStream)
            .where(IngestStream.id == stream_pk)
            .values(updated_at=utcnow() - timedelta(seconds=5))
        )
    survivor = registries(lease_s=2.0, retry_s=0.2, sweep_s=0.2)
    survivor.start_worker()  # no batch will reach it: only its sweep finds the stream
    wait_until(lambda: incisions_and_fits(db, trial_id)[0] == list(range(1, 13)), 120, "analysis")
    survivor.close(timeout=300)
    assert incisions_and_fits(db, trial_id) == (list(range(1, 13)), 1)
