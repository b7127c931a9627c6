"""Server-side serial ingest end to end: scalpel-emu on a real pseudo-terminal, read with
pyserial, segmented, stored in a real SQLite file, completed and fitted; and its faults."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker
from tests import factories

from forceskill.analysis import pipeline as analysis
from forceskill.instrument.emulator import EmulatorOptions, run_emulator
from forceskill.instrument.protocol import Protocol
from forceskill.reference_data import data_dir, load_trials
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.ingest import IngestRegistry, start_serial, stop
from forceskill.services.ingest.live import LiveHub
from forceskill.services.ingest.pipeline import PipelineSettings
from forceskill.storage.models import (
    Incision,
    ModelFit,
    StreamChunk,
    Trial,
    TrialFeatures,
    TrialStatus,
    UserRole,
)
from forceskill.storage.models_ingest import IngestState, IngestStream

pytestmark = pytest.mark.timeout(180)

RATE_HZ = 1000  # time-compressed replay: the 30 Hz profiles, one script sample per tick
SCALE_N = 4.0
TOLERANCE_N = 0.06


@pytest.fixture
def trainee_trial(db: sessionmaker[Session]) -> tuple[Principal, int]:
    """A trainee and a recording trial of their subject (30 Hz, 10 N reference, uncalibrated)."""
    with db() as session:
        world = factories.build_world(session)
        trial = factories.recording_trial(session, world.subject.id)
        session.commit()
    return Principal(world.trainee, ROLE_SCOPES[UserRole.TRAINEE], "session"), trial.id


@pytest.fixture
def registry(db: sessionmaker[Session], tmp_path: Path) -> Iterator[IngestRegistry]:
    registry = IngestRegistry(db, LiveHub(), extra_ports=["/dev/pts/*", str(tmp_path / "*")])
    yield registry
    registry.close(timeout=60)


def reference_profiles() -> np.ndarray:
    """Reference trial B (12 incisions) in newtons, shape (12, 180)."""
    return next(t for t in load_trials() if t.label == "B").profiles * SCALE_N


def replay_options(pause_s: float, **faults: object) -> EmulatorOptions:
    return EmulatorOptions(
        rate_hz=RATE_HZ,
        script=data_dir() / "forces.csv",
        trial="B",
        force_scale=SCALE_N,
        script_rate_hz=RATE_HZ,
        pause_s=pause_s,
        **faults,  # type: ignore[arg-type]
    )


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def finished_stream(db: sessionmaker[Session], stream_pk: int, timeout: float) -> IngestStream:
    def done() -> bool:
        with db() as session:
            return session.get(IngestStream, stream_pk).state is not IngestState.RUNNING

    wait_until(done, timeout, "the ingest session to end")
    with db() as session:
        stream = session.get(IngestStream, stream_pk)
        list(stream.gaps)
        return stream


def stored(db: sessionmaker[Session], trial_id: int) -> list[Incision]:
    with db() as session:
        return list(
            session.scalars(
                select(Incision).where(Incision.trial_id == trial_id).order_by(Incision.index)
            )
        )


def assert_matches_replay(incisions: list[Incision], profiles: np.ndarray, pause: int) -> None:
    """Stored profiles equal the replayed force from their onset (host seq = script sample).

    Tolerance: emulator noise 8 counts per channel (11 counts differential, 0.003 N at
    3752 counts/N; 4 sigma 0.012 N), counts quantisation 0.0003 N, and the drift compensator
    following rests inside a cut (|f| < 0.15 N for 0.5 s at tau = 1 s), which moves the zero
    by up to 0.04 N within trial B's cuts. After a confirmed end the profile is zero by design.
    """
    force = np.concatenate(
        [np.zeros(pause)] + [np.concatenate([p, np.zeros(pause)]) for p in profiles]
    )
    force = np.concatenate([force, np.zeros(1000)])
    assert [i.index for i in incisions] == list(range(1, 13))
    for incision, start in zip(incisions, pause + np.arange(12) * (180 + pause), strict=True):
        got = np.asarray(incision.force_n)
        want = force[incision.first_seq : incision.first_seq + got.size]
        kept = got != 0.0
        assert abs(incision.first_seq - start) <= 12  # onset = foot of the rise - 0.2 s
        assert np.max(np.abs(got - want)[kept]) < TOLERANCE_N
        assert np.allclose(incision.force_normalised, got / 10.0)
        assert incision.side.value == ("upper" if incision.index % 2 else "lower")


def fitted(db: sessionmaker[Session], trial_id: int) -> tuple[ModelFit, TrialFeatures]:
    def has_fit() -> bool:
        with db() as session:
            return session.get(Trial, trial_id).status is TrialStatus.FITTED

    wait_until(has_fit, 120, "the trial to be fitted")
    with db() as session:
        fit = session.scalar(select(ModelFit).where(ModelFit.trial_id == trial_id))
        features = session.scalar(select(TrialFeatures).where(TrialFeatures.model_fit_id == fit.id))
        return fit, features


@pytest.mark.parametrize("protocol", [Protocol.FRAMED, Protocol.TEXT])
def test_an_emulated_reference_trial_is_read_segmented_completed_and_fitted(
    db, registry, trainee_trial, protocol: Protocol
) -> None:
    principal, trial_id = trainee_trial
    pause = 100
    # lossless: a busy machine must not make the emulator drop what this test compares
    options = replay_options(pause / RATE_HZ, protocol=protocol.value, lossless=True)
    with run_emulator(options) as emu:
        stream = start_serial(
            registry,
            principal,
            trial_id=trial_id,
            port=emu.path,
            protocol=None,  # auto-detected
            settings=PipelineSettings(incisions_per_trial=12, window_samples=180),
        )
        done = finished_stream(db, stream.id, timeout=60)
    assert done.state is IngestState.COMPLETE and done.protocol == protocol.value
    assert done.nominal_calibration and done.sensitivity_counts_per_n == 3752.0
    assert done.dropped_samples == 0 and done.crc_errors == 0
    assert done.device_serial == "EMU-0001" and done.firmware_version
    incisions = stored(db, trial_id)
    profiles = reference_profiles()
    assert_matches_replay(incisions, profiles, pause)

    fit, features = fitted(db, trial_id)
    original = analysis.analyse_trial(
        profiles, analysis_reference(), dt=1 / 30, force_scale=10.0
    ).to_dict()
    # Ingest differs from the originals by the onset alignment (up to 11 samples on cut 1 of
    # trial B, 6 on the others, which changes how much rest each window holds), 0.003 N noise
    # and the baseline followed inside cuts (<= 0.04 N). Over three noise seeds that moved the
    # HMM state means by <= 0.006, dwell times by <= 2 %, features by <= 0.04 (reference-PCA
    # units) and predicted scores by <= 0.05 points; the tolerances are about twice that,
    # still far below the predictors' own cross-validated error (0.37-1.5 points).
    np.testing.assert_allclose(fit.parameters["means"], original["fit"]["means"], atol=0.02)
    np.testing.assert_allclose(
        fit.parameters["dwell_time_s"], original["fit"]["dwell_time_s"], rtol=0.1
    )
    for name, value in original["features"].items():
        assert features.features["features"][name] == pytest.approx(value, abs=0.1), name
    got = [p["score"] for p in features.predictions["predictions"].values()]
    expected = [p["score"] for p in original["predictions"].values()]
    np.testing.assert_allclose(got, expected, atol=0.15)


def analysis_reference() -> analysis.ReferenceModel:
    from forceskill.services.assessment.fitting import shipped_reference

    return shipped_reference()


@pytest.mark.timeout(600)
def test_the_pty_closing_mid_trial_is_a_recorded_gap_and_the_trial_goes_on(
    db, registry, trainee_trial, tmp_path: Path
) -> None:
    """What the design guarantees at any machine load: every lost sample is a recorded gap (a
    reader too slow for the pty also makes the emulator drop samples, as the device would),
    what was read is stored, and the session goes on reading after the reconnect. On an idle
    machine nothing else is lost and the trial completes; under load cuts may lose samples."""
    principal, trial_id = trainee_trial
    pause = 1000
    link = tmp_path / "scalpel"
    close_after = pause + 180 + 500  # in the rest after the first cut
    options = replay_options(pause / RATE_HZ, link=link, close_after=close_after, reopen_ms=100)
    with run_emulator(options) as emu:
        stream = start_serial(
            registry, principal, trial_id=trial_id, port=str(link), protocol=Protocol.FRAMED
        )
        emu.wait_for_event("reopened", timeout=60)
        script_end = int(emu.wait_for_event("script-end", timeout=300))

        def read_to_the_script_end() -> bool:
            with db() as session:
                row = session.get(IngestStream, stream.id)
                return row.state is not IngestState.RUNNING or row.last_seq >= script_end

        wait_until(read_to_the_script_end, 300, "the reader to go on to the script's end")
        stop(registry, principal, stream.id)  # a complete session stays complete
        done = finished_stream(db, stream.id, timeout=60)
    assert done.state in (IngestState.COMPLETE, IngestState.STOPPED)
    assert done.reconnects == 1
    disconnects = [g for g in done.gaps if g.reason == "disconnect"]
    assert len(disconnects) == 1 and {g.reason for g in done.gaps} <= {"disconnect", "dropped"}
    # the samples still in the pty's buffer when it closed are lost with it, and those made
    # while it was closed: the gap spans the close, and reading goes on after it
    gap = disconnects[0]
    assert gap.first_missing <= close_after < gap.first_missing + gap.count <= done.last_seq
    assert not any(g.estimated for g in done.gaps)  # framed sequence numbers count exactly
    assert sum(g.count for g in done.gaps) == done.dropped_samples
    assert done.samples + done.dropped_samples == done.last_seq + 1  # none unaccounted
    with db() as session:
        chunks = session.scalar(
            select(func.sum(StreamChunk.n_samples)).where(StreamChunk.stream_id == done.stream_id)
        )
    assert chunks == done.samples
    incisions = len(stored(db, trial_id))
    assert incisions == 12 if done.state is IngestState.COMPLETE else incisions <= 12


def test_garbage_and_corrupted_frames_are_counted_and_good_frames_still_read(
    db, registry, trainee_trial
) -> None:
    principal, trial_id = trainee_trial
    pause = 100
    options = replay_options(pause / RATE_HZ, garbage_rate=0.02, corrupt_rate=0.02, seed=7)
    with run_emulator(options) as emu:
        stream = start_serial(registry, principal, trial_id=trial_id, port=emu.path)
        done = finished_stream(db, stream.id, timeout=60)
    assert done.state is IngestState.COMPLETE
    assert done.crc_errors + done.malformed > 0 and done.garbage_bytes > 0
    assert done.dropped_samples > 0 and {g.reason for g in done.gaps} == {"dropped"}
    assert len(stored(db, trial_id)) == 12


def test_stop_ends_a_running_session_and_keeps_its_samples(db, registry, trainee_trial) -> None:
    principal, trial_id = trainee_trial
    with run_emulator(EmulatorOptions(rate_hz=200)) as emu:
        stream = start_serial(registry, principal, trial_id=trial_id, port=emu.path)

        def some_samples() -> bool:
            with db() as session:
                return session.get(IngestStream, stream.id).samples > 50

        wait_until(some_samples, 30, "samples to be stored")
        status = stop(registry, principal, stream.id)
    assert status.stream.state is IngestState.STOPPED and not status.live
    s = status.stream
    assert s.samples > 50 and s.samples + s.dropped_samples == s.last_seq + 1  # none unaccounted
    with db() as session:
        assert session.get(Trial, trial_id).status is TrialStatus.RECORDING
