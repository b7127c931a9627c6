"""Orphan recordings: the server stops a serial session nobody watches or uses (its emulator
process ends, its samples stay), lists recording trials for a station to find again, discards
one with what it recorded, and ends at start what a dead server process left running."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker
from tests import factories
from tests.event_loop import run_coroutine
from tests.processes import children_named

from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.errors import Conflict, NotFound
from forceskill.services.ingest import EMULATOR_PORT, IngestRegistry, start_serial
from forceskill.services.ingest.abandon import AbandonWatch
from forceskill.services.ingest.live import LiveHub, Subscription
from forceskill.services.ingest.recordings import discard_recording, list_recordings
from forceskill.storage.models import (
    AuditEntry,
    Incision,
    StreamChunk,
    Trial,
    TrialStatus,
    UserRole,
)
from forceskill.storage.models_ingest import IngestSource, IngestState, IngestStream

pytestmark = pytest.mark.timeout(120)


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


@dataclass
class FakeSession:
    """A running serial session as the watch sees it."""

    stream_pk: int
    trial_id: int
    last_active: float
    stops: list[str] = field(default_factory=list)

    def touch(self) -> None:
        self.last_active = CLOCK[0]

    def stop(self, timeout: float = 5.0, reason: str | None = None) -> None:
        self.stops.append(reason or "")


CLOCK = [0.0]


class Presence:
    """Viewers on other processes, as the broker would report them."""

    def __init__(self, trials: set[int]) -> None:
        self.trials = trials

    def watched_elsewhere(self, trial_id: int) -> bool:
        return trial_id in self.trials


def test_only_a_session_without_viewer_or_activity_for_the_whole_time_is_stopped(db) -> None:
    CLOCK[0] = 100.0
    quiet = FakeSession(1, 11, last_active=0.0)
    busy = FakeSession(2, 12, last_active=95.0)  # cut 5 s ago
    watched_here = FakeSession(3, 13, last_active=0.0)
    watched_elsewhere = FakeSession(4, 14, last_active=0.0)
    sessions = [quiet, busy, watched_here, watched_elsewhere]
    hub = LiveHub(presence=Presence({14}))

    async def browser() -> Subscription:  # a live socket of trial 13 in this process
        return hub.subscribe(13)

    subscription = run_coroutine(browser())
    running = lambda: [s for s in sessions if not s.stops]  # noqa: E731  # a stop ends it
    watch = AbandonWatch(running, hub, db, after_s=60.0, clock=lambda: CLOCK[0])

    assert watch.check_once() == [1]
    assert quiet.stops and "no live viewer" in quiet.stops[0]
    assert not (busy.stops or watched_here.stops or watched_elsewhere.stops)
    # a viewer counts as activity: once it leaves, the full time runs again from there
    hub.unsubscribe(subscription)
    hub.presence = Presence(set())
    CLOCK[0] = 100.0 + 59.0
    assert watch.check_once() == [2]  # its last cut was 64 s ago
    CLOCK[0] = 100.0 + 61.0
    assert sorted(watch.check_once()) == [3, 4]
    with db() as session:
        rows = list(session.scalars(select(AuditEntry).where(AuditEntry.action == "stop")))
    assert [(r.user_id, r.entity_id, r.details["reason"]) for r in rows][:1] == [
        (None, 1, "abandoned")
    ]


def test_the_audit_row_is_written_before_the_session_stops(db) -> None:
    CLOCK[0] = 100.0

    def audited() -> list[int]:
        with db() as session:
            stops = select(AuditEntry.entity_id).where(AuditEntry.action == "stop")
            return list(session.scalars(stops))

    @dataclass
    class Audited(FakeSession):
        """Records, at its stop, which stops were audited by then."""

        seen: list[int] = field(default_factory=list)

        def stop(self, timeout: float = 5.0, reason: str | None = None) -> None:
            self.seen.extend(audited())
            super().stop(timeout, reason)

    quiet = Audited(7, 17, last_active=0.0)
    watch = AbandonWatch(lambda: [quiet], LiveHub(), db, after_s=60.0, clock=lambda: CLOCK[0])
    assert watch.check_once() == [7]
    assert quiet.seen == [7]


@pytest.fixture
def trial(db: sessionmaker[Session]) -> tuple[Principal, int]:
    """A trainee's recording trial whose emulated cuts stay at rest (0.01 N reference force)."""
    with db() as session:
        world = factories.build_world(session)
        trial = factories.recording_trial(session, world.subject.id)
        trial.reference_force_n = 0.01
        session.commit()
    return Principal(world.trainee, ROLE_SCOPES[UserRole.TRAINEE], "session"), trial.id


@pytest.fixture
def registry(db: sessionmaker[Session]) -> Iterator[IngestRegistry]:
    registry = IngestRegistry(db, LiveHub(), abandoned_after_s=1.0)
    yield registry
    registry.close(timeout=60)


def stream_of(db: sessionmaker[Session], stream_pk: int) -> IngestStream:
    with db() as session:
        stream = session.get(IngestStream, stream_pk)
        session.expunge(stream)
        return stream


def stored_serial_stream(
    db: sessionmaker[Session], principal: Principal, trial_id: int, name: str, state: IngestState
) -> int:
    """A serial stream row in ``state`` with no session behind it; returns its pk."""
    with db() as session:
        stream = IngestStream(
            stream_id=name,
            trial_id=trial_id,
            user_id=principal.user.id,
            source=IngestSource.SERIAL,
            state=state,
            sensitivity_counts_per_n=3752.0,
            offset_counts=0.0,
            nominal_calibration=True,
        )
        session.add(stream)
        session.commit()
        return stream.id


def test_an_abandoned_emulator_session_is_stopped_its_process_ends_and_samples_stay(
    db, registry, trial
) -> None:
    principal, trial_id = trial
    stream = start_serial(registry, principal, trial_id=trial_id, port=EMULATOR_PORT)
    emulators = children_named(os.getpid(), "scalpel-emu")
    assert len(emulators) == 1
    wait_until(lambda: stream_of(db, stream.id).state is not IngestState.RUNNING, 60, "the stop")
    ended = stream_of(db, stream.id)
    assert ended.state is IngestState.STOPPED and "no live viewer" in (ended.error or "")
    assert ended.samples > 0
    with db() as session:
        assert session.get(Trial, trial_id).status is TrialStatus.RECORDING
        assert session.scalar(
            select(StreamChunk.id).where(StreamChunk.stream_id == stream.stream_id)
        )
        audit = session.scalars(
            select(AuditEntry).where(AuditEntry.action == "stop", AuditEntry.entity_id == stream.id)
        ).one()
    assert audit.user_id is None and audit.details["reason"] == "abandoned"
    wait_until(lambda: not children_named(os.getpid(), "scalpel-emu"), 30, "the emulator to end")
    registry.release_emulator(registry.reserve_emulator(principal.user.id))  # its place is free
    (listed,) = list_recordings(registry, principal)
    assert (listed.trial_id, listed.state, listed.live) == (trial_id, IngestState.STOPPED, False)
    assert listed.started_by_you and listed.ended_reason == ended.error


def test_discard_stops_the_session_and_deletes_the_trial_with_its_samples(db, trial) -> None:
    principal, trial_id = trial
    registry = IngestRegistry(db, LiveHub())  # never abandoned during the test
    try:
        stream = start_serial(registry, principal, trial_id=trial_id, port=EMULATOR_PORT)
        wait_until(lambda: stream_of(db, stream.id).samples > 0, 30, "stored samples")
        (listed,) = list_recordings(registry, principal)
        assert (listed.session_id, listed.live, listed.state) == (
            stream.id,
            True,
            IngestState.RUNNING,
        )
        with pytest.raises(Conflict, match="holds 0 incisions, not the 3"):
            discard_recording(registry, principal, trial_id, incisions=3)
        assert registry.serial_session(stream.id) is not None  # refused: nothing stopped
        discard_recording(registry, principal, trial_id, incisions=0)
        with db() as session:
            assert session.get(Trial, trial_id) is None
            assert session.get(IngestStream, stream.id) is None
            assert session.scalar(select(Incision.id).where(Incision.trial_id == trial_id)) is None
            actions = [
                (e.action, e.entity, e.details.get("reason"))
                for e in session.scalars(select(AuditEntry).order_by(AuditEntry.id))
            ][-2:]
        assert actions == [
            ("stop", "ingest_stream", None),
            ("discard", "trial", "discarded_recording"),
        ]
        wait_until(lambda: not children_named(os.getpid(), "scalpel-emu"), 30, "the emulator")
        with pytest.raises(NotFound):
            discard_recording(registry, principal, trial_id, incisions=0)
    finally:
        registry.close(timeout=60)


def test_a_serial_session_a_dead_process_left_running_is_ended_on_start(db, trial) -> None:
    principal, trial_id = trial
    left_pk = stored_serial_stream(db, principal, trial_id, "serial-left", IngestState.RUNNING)
    registry = IngestRegistry(db, LiveHub())
    try:
        assert registry.end_orphaned_serial() == 1
        assert registry.end_orphaned_serial() == 0
    finally:
        registry.close()
    ended = stream_of(db, left_pk)
    assert ended.state is IngestState.STOPPED and "restarted" in (ended.error or "")


def test_a_stopped_stream_is_not_listed_live_while_its_thread_finishes(db, trial) -> None:
    principal, trial_id = trial
    stored_serial_stream(db, principal, trial_id, "serial-ending", IngestState.STOPPED)

    @dataclass
    class Finishing:
        """A registry whose session and pipeline for the stream have not gone yet."""

        session_factory: sessionmaker[Session]

        def serial_session(self, stream_pk: int) -> object:
            return object()

        def pipeline(self, stream_id: str) -> object:
            return object()

    (listed,) = list_recordings(Finishing(db), principal)  # type: ignore[arg-type]
    assert (listed.state, listed.live) == (IngestState.STOPPED, False)
