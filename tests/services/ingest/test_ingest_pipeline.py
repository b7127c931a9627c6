"""The ingest pipeline on raw rows: calibration, segmentation, storage, replay after restart."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker
from tests import factories

from forceskill.reference_data import load_trials
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.errors import Conflict, Forbidden, InvalidInput, NotFound
from forceskill.services.ingest import IngestRegistry, accept_batch
from forceskill.services.ingest.live import LiveHub
from forceskill.services.ingest.pipeline import PipelineSettings, StreamPipeline
from forceskill.services.jobs.fit_jobs import TRIAL_FIT
from forceskill.services.jobs.submit import install_dispatcher
from forceskill.storage.models import (
    Calibration,
    Incision,
    Instrument,
    StreamChunk,
    Trial,
    TrialStatus,
    UserRole,
)
from forceskill.storage.models_ingest import IngestState, IngestStream
from forceskill.storage.models_jobs import Job, JobState

SCALE_N = 4.0
PAUSE = 100
BASE = 10_000_000


def recording_trial(db: sessionmaker[Session], world: factories.World, calibrated: bool) -> Trial:
    with db() as session:
        trial = factories.recording_trial(session, world.subject.id)
        if calibrated:
            instrument = Instrument(serial="SC-1", name="scalpel")
            instrument.calibrations.append(
                Calibration(sensitivity_counts_per_n=3000.0, offset_counts=50.0)
            )
            session.add(instrument)
            session.flush()
            trial.instrument_id = instrument.id
            trial.calibration_id = instrument.calibrations[0].id
        session.commit()
        return trial


@pytest.fixture
def registries(db: sessionmaker[Session]) -> Iterator[Callable[..., IngestRegistry]]:
    """New registries (one per simulated server process), closed after the test."""
    made: list[IngestRegistry] = []

    def make(**kwargs: object) -> IngestRegistry:
        made.append(IngestRegistry(db, LiveHub(), **kwargs))
        return made[-1]

    yield make
    for registry in made:
        registry.close(timeout=60)


def trainee(world: factories.World) -> Principal:
    return Principal(world.trainee, ROLE_SCOPES[UserRole.TRAINEE], "session")


def timeline(profiles: np.ndarray) -> np.ndarray:
    """Force replayed: rest, then each profile followed by rest; shape (PAUSE + 12 * 280,)."""
    pieces = [np.zeros(PAUSE)] + [np.concatenate([p, np.zeros(PAUSE)]) for p in profiles]
    return np.concatenate(pieces)


def reference_rows(sensitivity: float, seed: int = 0) -> tuple[list[list[int]], np.ndarray]:
    """Raw rows replaying reference trial B scaled to newtons, and the replayed force."""
    profiles = next(t for t in load_trials() if t.label == "B").profiles * SCALE_N
    force = timeline(profiles)
    rng = np.random.default_rng(seed)
    active = BASE + np.rint(force * sensitivity + rng.normal(0, 8, force.size)).astype(int)
    reference = BASE // 2 + np.rint(rng.normal(0, 8, force.size)).astype(int)
    rows = [
        [k, k * 33_333, int(a), int(r), 0]
        for k, (a, r) in enumerate(zip(active, reference, strict=True))
    ]
    return rows, force


def assert_profiles_match(
    stored: list[tuple[int, list[float]]], force: np.ndarray, tolerance_n: float
) -> None:
    """Each stored profile equals the replayed force from its onset, within ``tolerance_n``.

    Samples after a confirmed end are zero by design; the replayed force there is at rest.
    """
    starts = PAUSE + np.arange(12) * (180 + PAUSE)
    assert len(stored) == 12
    for (onset, profile), start in zip(stored, starts, strict=True):
        got = np.asarray(profile)
        want = force[onset : onset + got.size]
        kept = got != 0.0
        # the segmenter aligns at the foot of the rise minus 0.2 s; cut 1 of trial B has a
        # 0.16 N bump 11 samples before its rise
        assert abs(onset - start) <= 12
        assert np.max(np.abs(got - want)[kept]) < tolerance_n
        assert np.all(np.abs(want[~kept]) < 0.15 + tolerance_n)


def post(
    registry: IngestRegistry,
    principal: Principal,
    trial_id: int,
    rows,
    size: int = 250,
    device: dict[str, str] | None = None,
):
    acks = []
    for start in range(0, len(rows), size):
        batch = rows[start : start + size]
        acks.append(
            accept_batch(
                registry,
                principal,
                stream_id="bridge-test",
                trial_id=trial_id,
                first_seq=batch[0][0],
                samples=batch,
                device=device,
            )
        )
    assert registry.drain(timeout=60)
    return acks


def stored_profiles(db: sessionmaker[Session], trial_id: int) -> list[tuple[int, list[float]]]:
    """(onset seq, force_n) of the trial's incisions in order."""
    with db() as session:
        rows = session.scalars(
            select(Incision).where(Incision.trial_id == trial_id).order_by(Incision.index)
        )
        return [(r.first_seq, r.force_n) for r in rows]


def test_bridge_rows_give_the_twelve_reference_incisions(db, world, registries) -> None:
    trial = recording_trial(db, world, calibrated=True)
    registry = registries(default_settings=PipelineSettings(12, 180))
    rows, force = reference_rows(sensitivity=3000.0)
    acks = post(registry, trainee(world), trial.id, rows, device={"serial_number": "SC-1"})
    assert not any(a.duplicate for a in acks)
    stored = stored_profiles(db, trial.id)
    assert {len(p) for _, p in stored} == {180}
    # noise: 8 counts per channel, 11 counts differential = 0.004 N, 4 sigma 0.015 N; the drift
    # compensator also follows rests inside a cut (|f| < 0.15 N for 0.5 s, tau 1 s), which
    # moves the zero by up to 0.04 N within one of trial B's cuts.
    assert_profiles_match(stored, force, tolerance_n=0.06)
    registry.close(timeout=60)  # waits for the fit started on completion
    with db() as session:
        trial_row = session.get(Trial, trial.id)
        stream = session.scalar(select(IngestStream))
        assert trial_row.status is TrialStatus.FITTED
        assert stream.samples == len(rows) and stream.incisions == 12
        assert stream.sensitivity_counts_per_n == 3000.0 and not stream.nominal_calibration
        assert session.scalar(select(func.count(StreamChunk.id))) == len(acks)


class StatusAtCompletion(LiveHub):
    """A hub noting the trial's stored status when ``trial_complete`` is published."""

    def __init__(self, db: sessionmaker[Session]) -> None:
        super().__init__()
        self.db = db
        self.seen: list[TrialStatus] = []

    def publish(self, trial_id: int, message: dict) -> None:
        if message["type"] == "trial_complete":
            with self.db() as session:
                self.seen.append(session.get(Trial, trial_id).status)
        super().publish(trial_id, message)


def test_trial_complete_goes_live_only_once_the_trial_is_stored_complete(db, world) -> None:
    trial = recording_trial(db, world, calibrated=True)
    hub = StatusAtCompletion(db)
    registry = IngestRegistry(db, hub, default_settings=PipelineSettings(12, 180))
    rows, _ = reference_rows(sensitivity=3000.0)
    post(registry, trainee(world), trial.id, rows, device={"serial_number": "SC-1"})
    registry.close(timeout=60)
    assert hub.seen == [TrialStatus.COMPLETE]


def await_fit_job(db: sessionmaker[Session]) -> None:
    """Wait until the completed trial's fit job is submitted (the reference is built first)."""
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        with db() as session:
            if session.scalar(select(func.count(Job.id))):
                return
        time.sleep(0.05)
    raise AssertionError("no fit job was submitted")


def test_closing_leaves_a_fit_no_worker_takes_queued_and_says_so(db, world, caplog) -> None:
    trial = recording_trial(db, world, calibrated=True)
    install_dispatcher(db, lambda job_id: None)  # a job runtime elsewhere that never takes it
    registry = IngestRegistry(db, LiveHub(), default_settings=PipelineSettings(12, 180))
    rows, _ = reference_rows(sensitivity=3000.0)
    post(registry, trainee(world), trial.id, rows, device={"serial_number": "SC-1"})
    await_fit_job(db)
    with caplog.at_level(logging.WARNING, logger="forceskill.services.ingest.registry"):
        registry.close(timeout=0.5)
    assert f"fit-trial-{trial.id}" in caplog.text and "stays stored" in caplog.text
    waiter = next(t for t in threading.enumerate() if t.name == f"fit-trial-{trial.id}")
    with db() as session:
        job = session.scalar(select(Job).where(Job.kind == TRIAL_FIT))  # not the evidence job
        assert job.state is JobState.QUEUED
        assert session.get(Trial, trial.id).status is TrialStatus.COMPLETE
        job.state, job.error = JobState.FAILED, "failed by the test"  # lets the waiter return
        session.commit()
    waiter.join(timeout=30)
    assert not waiter.is_alive()


def test_resent_batches_are_acknowledged_without_a_second_insert(db, world, registries) -> None:
    trial = recording_trial(db, world, calibrated=False)
    registry = registries()
    rows, _ = reference_rows(sensitivity=3752.0)
    first = post(registry, trainee(world), trial.id, rows[:1000])
    again = post(registry, trainee(world), trial.id, rows[:1000])
    assert all(a.duplicate for a in again) and not any(a.duplicate for a in first)
    with db() as session:
        assert session.scalar(select(func.sum(StreamChunk.n_samples))) == 1000
        stream = session.scalar(select(IngestStream))
        assert stream.samples == 1000 and stream.nominal_calibration
        assert "nominal calibration" in session.get(Trial, trial.id).notes


def test_a_restarted_server_rebuilds_the_stream_and_finds_the_same_incisions(
    db, world, registries
) -> None:
    rows, _ = reference_rows(sensitivity=3752.0)
    first, second, third = len(rows) // 3 + 37, 2 * len(rows) // 3 + 11, len(rows)
    trial = recording_trial(db, world, calibrated=False)
    post(registries(), trainee(world), trial.id, rows[:first])  # stored and processed
    stopped = registries()
    stopped.close()  # a server that stores but stops before processing
    for start in range(first, second, 250):
        batch = rows[start : min(start + 250, second)]
        accept_batch(stopped, trainee(world), stream_id="bridge-test", trial_id=trial.id,
                     first_seq=batch[0][0], samples=batch)  # fmt: skip
    with db() as session:
        stream = session.scalar(select(IngestStream))
        assert stream.last_seq == second - 1 and stream.processed_seq < first
    restarted = registries()  # a new process: rebuilds from the processed chunks, goes on
    post(restarted, trainee(world), trial.id, rows[second:third])
    interrupted = np.array([p for _, p in stored_profiles(db, trial.id)])

    with db() as session:
        trial2 = factories.recording_trial(session, world.other_subject.id, "S02-live")
        session.commit()
    principal = Principal(world.other_trainee, ROLE_SCOPES[UserRole.TRAINEE], "session")
    registry = registries()
    for start in range(0, len(rows), 250):
        batch = rows[start : start + 250]
        accept_batch(registry, principal, stream_id="bridge-other", trial_id=trial2.id,
                     first_seq=batch[0][0], samples=batch)  # fmt: skip
    assert registry.drain(60)
    uninterrupted = np.array([p for _, p in stored_profiles(db, trial2.id)])
    assert interrupted.shape == (12, 120)
    np.testing.assert_array_equal(interrupted, uninterrupted)


def test_access_and_bad_batches_are_refused_and_change_nothing(db, world, registries) -> None:
    trial = recording_trial(db, world, calibrated=False)
    registry = registries()
    rows, _ = reference_rows(sensitivity=3752.0)
    other = Principal(world.other_trainee, ROLE_SCOPES[UserRole.TRAINEE], "session")
    with pytest.raises(NotFound, match=f"^no trial with id {trial.id}$"):
        accept_batch(
            registry, other, stream_id="x", trial_id=trial.id, first_seq=0, samples=rows[:5]
        )
    read_only = Principal(world.trainee, frozenset({"read"}), "token")
    with pytest.raises(Forbidden, match="ingest"):
        accept_batch(
            registry, read_only, stream_id="x", trial_id=trial.id, first_seq=0, samples=rows[:5]
        )
    bad = [row[:] for row in rows[:5]]
    bad[3][0] = 1  # sequence goes back
    with pytest.raises(InvalidInput, match="does not increase"):
        accept_batch(
            registry, trainee(world), stream_id="x", trial_id=trial.id, first_seq=0, samples=bad
        )
    accept_batch(
        registry, trainee(world), stream_id="x", trial_id=trial.id, first_seq=0, samples=rows[:5]
    )
    # stream x records `trial`: a batch of it for another trial is answered about that trial
    # as a new stream's would be (it is complete), naming neither `trial` nor its id
    with pytest.raises(Conflict, match=f"^trial {world.trial.label} is complete"):
        accept_batch(
            registry,
            trainee(world),
            stream_id="x",
            trial_id=world.trial.id,
            first_seq=5,
            samples=rows[5:9],
        )
    with db() as session:
        assert session.scalar(select(func.sum(StreamChunk.n_samples))) == 5


def test_finding_9_a_stream_whose_processing_fails_says_why_and_stops(
    db, world, registries, monkeypatch: pytest.MonkeyPatch
) -> None:
    trial = recording_trial(db, world, calibrated=False)
    registry = registries()
    ended: list[dict] = []
    monkeypatch.setattr(registry.hub, "publish", lambda trial_id, message: ended.append(message))

    def broken(self: StreamPipeline, rows: object, *, store: bool = True) -> None:
        raise FloatingPointError("a sample became infinite")

    monkeypatch.setattr(StreamPipeline, "feed", broken)
    rows, _ = reference_rows(sensitivity=3752.0)
    post(registry, trainee(world), trial.id, rows[:250])  # stored and acknowledged
    with db() as session:
        stream = session.scalar(select(IngestStream))
        assert stream.state is IngestState.FAILED
        assert stream.error == "processing failed: FloatingPointError: a sample became infinite"
    assert ended[-1] == {
        "type": "ingest_ended",
        "state": "failed",
        "error": stream.error,
        "trial_id": trial.id,
    }
    with pytest.raises(Conflict, match="failed"):  # not retried, not stalled: ended
        post(registry, trainee(world), trial.id, rows[250:500])


def test_finding_13_gaps_keep_every_sequence_number_accounted_for(db, world, registries) -> None:
    """A bridge whose buffer overflowed reports the lost batches after later ones; the server
    records jumps nobody reported, skips repeats, and refuses gaps over stored samples."""
    trial = recording_trial(db, world, calibrated=False)
    registry = registries()
    rows, _ = reference_rows(sensitivity=3752.0)

    def send(first: int, n: int, *gaps: tuple[int, int, str]) -> None:
        accept_batch(
            registry,
            trainee(world),
            stream_id="bridge-gaps",
            trial_id=trial.id,
            first_seq=first,
            samples=rows[first : first + n],
            gaps=[{"first_missing": f, "count": c, "reason": r} for f, c, r in gaps],
        )

    send(20, 10)  # 0..19 were lost before anything was stored
    send(30, 10, (0, 10, "bridge_overflow"))
    send(40, 10, (10, 10, "bridge_overflow"))
    send(60, 10)  # 50..59 missing, not reported (yet): recorded as unreported
    send(70, 10, (50, 10, "bridge_overflow"), (10, 10, "bridge_overflow"))  # repeats: skipped
    with pytest.raises(Conflict, match="overlaps stored samples"):
        send(80, 10, (35, 2, "dropped"))
    with db() as session:
        stream = session.scalar(select(IngestStream))
        assert [(g.first_missing, g.count, g.reason) for g in stream.gaps] == [
            (0, 10, "bridge_overflow"),
            (10, 10, "bridge_overflow"),
            (50, 10, "unreported"),
        ]
        assert stream.samples == 50 and stream.dropped_samples == 30 and stream.last_seq == 79
