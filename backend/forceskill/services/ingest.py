"""Live ingest use cases: serial sessions, bridge batches, status, tare, stop, fitting.

Two paths feed the same :class:`~forceskill.services.ingest_pipeline.StreamPipeline`:

* **serial**: the server opens a local port (or starts the emulator) and a background thread
  reads it (:mod:`forceskill.services.ingest_serial`);
* **bridge**: ``forceskill bridge`` next to the scalpel posts batches over a WebSocket;
  :func:`accept_batch` stores each exactly once, keyed by (stream id, first sequence number),
  and returns only after the commit, so an acknowledgement means durable.

The :class:`IngestRegistry` (one per server process, on ``app.state``) holds the running
serial sessions and the bridge pipelines. Access: the ``ingest`` scope, and the subject must be
visible to the caller (a trainee ingests only into their own subject's trials).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any
from uuid import uuid4

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from forceskill import reference_data
from forceskill.instrument.calibration import NOMINAL_SENSITIVITY
from forceskill.instrument.emulator import (
    EmulatorError,
    EmulatorOptions,
    firmware_dir,
    run_emulator,
)
from forceskill.instrument.ports import SerialPortInfo, list_serial_ports
from forceskill.instrument.protocol import Protocol
from forceskill.instrument.reader import ScalpelConnectionError, ScalpelReader
from forceskill.services import audit
from forceskill.services.access import Principal, can_read_subject
from forceskill.services.errors import Conflict, Forbidden, InvalidInput, NotFound
from forceskill.services.ingest_pipeline import (
    ROW_COLUMNS,
    PipelineSettings,
    Row,
    SampleRowError,
    StreamPipeline,
    validate_rows,
)
from forceskill.services.ingest_serial import ReaderFactory, SerialIngest
from forceskill.services.live import LiveHub
from forceskill.services.trials import get_trial
from forceskill.storage.base import utcnow
from forceskill.storage.engine import transaction
from forceskill.storage.models import Calibration as CalibrationRow
from forceskill.storage.models import (
    IngestGap,
    IngestSource,
    IngestState,
    IngestStream,
    StreamChunk,
    Trial,
    TrialStatus,
)

logger = logging.getLogger(__name__)

EMULATOR_PORT = "emulator"
EMULATOR_REPLAY_TRIAL = "E"  # a reference trial with 12 incisions
"""The pseudo-port that makes the server start ``scalpel-emu`` and read its pty."""

NOMINAL_NOTE = (
    "Recorded with the nominal calibration ({:.0f} counts/N) because the trial has no "
    "load-test calibration; forces are approximate."
)


@dataclass(frozen=True)
class BatchAck:
    """The answer to one bridge batch: stored now, or stored before (a resend)."""

    stream_id: str
    first_seq: int
    n_samples: int
    duplicate: bool


@dataclass(frozen=True)
class StreamStatus:
    """A stream's stored row with what only the running process knows."""

    stream: IngestStream
    live: bool
    rate_hz: float | None
    trial_incisions: int


class IngestRegistry:
    """Running serial sessions, bridge pipelines and their processing worker (one a process).

    Bridge batches are acknowledged once stored; a single worker thread then processes the
    stored chunks of each stream in order (calibration, drift, segmentation, incisions), with
    the database as its queue: memory stays bounded however far processing falls behind, and
    a restart resumes after the stream's ``processed_seq``.

    Parameters
    ----------
    session_factory : sessionmaker
        Opens the ingest transactions (independent of request transactions).
    hub : LiveHub
        Live output of every stream.
    reader_factory : callable
        Builds serial readers (``ScalpelReader``).
    default_settings : PipelineSettings
        Segmentation settings of bridge streams.
    chunks_per_step : int
        Stored chunks the worker processes in one transaction.
    """

    def __init__(
        self,
        session_factory: sessionmaker[Session],
        hub: LiveHub,
        *,
        reader_factory: ReaderFactory = ScalpelReader,
        default_settings: PipelineSettings | None = None,
        chunks_per_step: int = 5,
    ) -> None:
        self.session_factory = session_factory
        self.hub = hub
        self.reader_factory = reader_factory
        self.default_settings = default_settings or PipelineSettings()
        self.chunks_per_step = chunks_per_step
        self._lock = threading.Lock()
        self._serial: dict[int, SerialIngest] = {}
        self._pipelines: dict[str, StreamPipeline] = {}
        self._stream_locks: dict[str, threading.Lock] = {}
        self._workers: list[threading.Thread] = []
        self._dirty: set[str] = set()
        self._wake = threading.Condition(self._lock)
        self._busy = False
        self._closed = False
        self._processor: threading.Thread | None = None

    @contextlib.contextmanager
    def stream_lock(self, stream_id: str) -> Iterator[None]:
        """Serialise the stored batches of one stream."""
        with self._lock:
            lock = self._stream_locks.setdefault(stream_id, threading.Lock())
        with lock:
            yield

    def serial_session(self, stream_pk: int) -> SerialIngest | None:
        with self._lock:
            session = self._serial.get(stream_pk)
        return session if session is not None and session.running else None

    def running_trials(self) -> set[int]:
        with self._lock:
            return {s.pipeline.trial_id for s in self._serial.values() if s.running}

    def pipeline(self, stream_id: str) -> StreamPipeline | None:
        with self._lock:
            return self._pipelines.get(stream_id)

    def drop_pipeline(self, stream_id: str) -> None:
        with self._lock:
            self._pipelines.pop(stream_id, None)

    def add_serial(self, ingest: SerialIngest) -> None:
        with self._lock:
            self._serial = {k: v for k, v in self._serial.items() if v.running}
            self._serial[ingest.stream_pk] = ingest

    # -- bridge processing -----------------------------------------------------------------

    def process_soon(self, stream_id: str) -> None:
        """Have the worker process the stream's stored, unprocessed chunks."""
        with self._lock:
            if self._closed:
                return
            self._dirty.add(stream_id)
            if self._processor is None:
                self._processor = threading.Thread(
                    target=self._process_loop, name="ingest-processor", daemon=True
                )
                self._processor.start()
            self._wake.notify()

    def drain(self, timeout: float) -> bool:
        """Wait until every stored chunk is processed; False if ``timeout`` passed first."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while self._dirty or self._busy:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._wake.wait(min(remaining, 0.1))
        return True

    def _process_loop(self) -> None:
        while True:
            with self._lock:
                while not self._dirty and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                stream_id = self._dirty.pop()
                self._busy = True
            try:
                more = self._process_step(stream_id)
            except Exception:
                logger.exception("processing stream %s failed; it is rebuilt next time", stream_id)
                self.drop_pipeline(stream_id)
                more = False
            with self._lock:
                if more:
                    self._dirty.add(stream_id)
                self._busy = False
                self._wake.notify_all()

    def _process_step(self, stream_id: str) -> bool:
        """Process up to ``chunks_per_step`` chunks; returns whether more are waiting.

        Chunks are read in a read-only transaction and processed outside any transaction;
        only the flush takes the write lock, so storing new batches never waits for analysis.
        """
        with transaction(self.session_factory) as session:
            stream = session.scalar(select(IngestStream).where(IngestStream.stream_id == stream_id))
            if stream is None:
                return False
            pipeline = self.pipeline(stream_id)
            if pipeline is None:
                pipeline = StreamPipeline(stream, stream.trial, self.hub)
                replayed = pipeline.replay(session)
                if replayed:
                    logger.info("stream %s: state rebuilt from %d samples", stream_id, replayed)
                with self._lock:
                    self._pipelines[stream_id] = pipeline
            after = -1 if pipeline.last_seq is None else pipeline.last_seq
            batches = list(
                session.scalars(
                    select(StreamChunk.samples)
                    .where(StreamChunk.stream_id == stream_id, StreamChunk.first_seq > after)
                    .order_by(StreamChunk.first_seq)
                    .limit(self.chunks_per_step + 1)
                )
            )
        if not batches:
            return False
        for samples in batches[: self.chunks_per_step]:
            pipeline.feed(samples["rows"], store=False)
        with transaction(self.session_factory) as session:
            completed = pipeline.flush(session).completed
        if completed:
            self.fit_in_background(pipeline.trial_id)
        return len(batches) > self.chunks_per_step

    # -- lifetime --------------------------------------------------------------------------

    def fit_in_background(self, trial_id: int) -> None:
        """Fit a completed trial on a worker thread (ingest and acknowledgements go on)."""
        worker = threading.Thread(
            target=fit_completed_trial,
            args=(self.session_factory, self.hub, trial_id),
            name=f"fit-trial-{trial_id}",
            daemon=True,
        )
        with self._lock:
            self._workers = [w for w in self._workers if w.is_alive()] + [worker]
        worker.start()

    def close(self, timeout: float = 5.0) -> None:
        """Stop serial sessions (each commits what it has), finish processing, wait for fits."""
        with self._lock:
            sessions = list(self._serial.values())
        for ingest in sessions:
            ingest.stop(timeout)
        self.drain(timeout)
        with self._lock:
            self._closed = True
            self._wake.notify_all()
            processor = self._processor
            workers = list(self._workers)
        if processor is not None:
            processor.join(timeout)
        for worker in workers:
            worker.join(timeout)


def fit_completed_trial(
    session_factory: sessionmaker[Session], hub: LiveHub, trial_id: int
) -> None:
    """Fit a complete trial with ``services.fitting`` if that service is installed.

    The reference model is computed before any transaction and stored in its own short one,
    so the database's write lock is held only for the fit of this trial.
    """
    try:
        from forceskill.services import fitting
    except ImportError:
        logger.info(
            "services.fitting is not available; trial %d stays complete, unfitted", trial_id
        )
        return
    try:
        fitting.shipped_reference()  # computed (and cached) before any lock is taken
        with transaction(session_factory) as session:
            fitting.active_reference(session)
        with transaction(session_factory) as session:
            trial = session.get(Trial, trial_id)
            if trial is None or trial.status is not TrialStatus.COMPLETE:
                return
            outcome = fitting.fit_trial(session, trial)
            fit_id = outcome.fit.id
    except InvalidInput as exc:
        logger.warning("trial %d was not fitted: %s", trial_id, exc.message)
        hub.publish(trial_id, {"type": "fit_failed", "trial_id": trial_id, "message": exc.message})
        return
    except Exception:
        logger.exception("fitting trial %d failed", trial_id)
        hub.publish(trial_id, {"type": "fit_failed", "trial_id": trial_id, "message": "fit error"})
        return
    logger.info("trial %d fitted (model fit %d)", trial_id, fit_id)
    hub.publish(trial_id, {"type": "fitted", "trial_id": trial_id, "model_fit_id": fit_id})


# -- access ---------------------------------------------------------------------------------


def ensure_can_ingest(session: Session, principal: Principal, trial: Trial) -> None:
    """The ``ingest`` scope and a subject the caller may see (trainees: their own)."""
    principal.require_scope("ingest")
    if not can_read_subject(session, principal, trial.subject):
        raise Forbidden(f"you may not record into trials of subject {trial.subject.code}")


def _trial_for_ingest(session: Session, principal: Principal, trial_id: int) -> Trial:
    trial = session.get(Trial, trial_id)
    if trial is None:
        raise NotFound(f"no trial with id {trial_id}")
    ensure_can_ingest(session, principal, trial)
    if trial.status is not TrialStatus.RECORDING:
        raise Conflict(f"trial {trial.label} is {trial.status.value}; start a new trial to record")
    return trial


def _stream_for(session: Session, principal: Principal, stream_pk: int) -> IngestStream:
    stream = session.get(IngestStream, stream_pk)
    if stream is None:
        raise NotFound(f"no ingest session with id {stream_pk}")
    ensure_can_ingest(session, principal, stream.trial)
    return stream


def list_ports(principal: Principal) -> list[SerialPortInfo]:
    """The server's serial ports, plus the emulator when this is a source checkout."""
    principal.require_scope("ingest")
    ports = list_serial_ports()
    try:
        firmware_dir()
    except EmulatorError:
        return ports
    emulator = SerialPortInfo(
        device=EMULATOR_PORT,
        description="scalpel-emu: the firmware core on a pseudo-terminal (synthetic trial)",
        hwid="emulator",
        vid=None,
        pid=None,
        serial_number=None,
        manufacturer=None,
        product=None,
    )
    return [*ports, emulator]


# -- streams --------------------------------------------------------------------------------


def _calibration_of(session: Session, trial: Trial) -> tuple[float, float, int | None]:
    """(sensitivity, offset, calibration id) of the trial, nominal when it has none."""
    if trial.calibration_id is not None:
        row = session.get(CalibrationRow, trial.calibration_id)
        if row is not None:
            return row.sensitivity_counts_per_n, row.offset_counts, row.id
    return NOMINAL_SENSITIVITY, 0.0, None


def _new_stream(
    session: Session,
    principal: Principal,
    trial: Trial,
    *,
    stream_id: str,
    source: IngestSource,
    settings: PipelineSettings,
    port: str | None = None,
    protocol: str | None = None,
    device: dict[str, Any] | None = None,
) -> IngestStream:
    sensitivity, offset, calibration_id = _calibration_of(session, trial)
    nominal = calibration_id is None
    if nominal:
        note = NOMINAL_NOTE.format(sensitivity)
        if note not in trial.notes:
            trial.notes = f"{trial.notes}\n{note}".strip()
    device = device or {}
    stream = IngestStream(
        stream_id=stream_id,
        trial_id=trial.id,
        user_id=principal.user.id,
        source=source,
        state=IngestState.RUNNING,
        port=port,
        protocol=protocol,
        device_serial=device.get("serial_number"),
        firmware_version=device.get("firmware_version"),
        calibration_id=calibration_id,
        sensitivity_counts_per_n=sensitivity,
        offset_counts=offset,
        nominal_calibration=nominal,
        incision_offset=len(trial.incisions),
        settings=settings.to_dict(),
        warnings=(
            [{"kind": "nominal_calibration", "seq": 0, "value": sensitivity, "message": note}]
            if nominal
            else []
        ),
    )
    session.add(stream)
    session.flush()
    audit.record(
        session, principal.user, "start", "ingest_stream", stream.id, trial=trial.id, source=source
    )
    return stream


def start_serial(
    registry: IngestRegistry,
    principal: Principal,
    *,
    trial_id: int,
    port: str,
    protocol: Protocol | None = None,
    settings: PipelineSettings | None = None,
) -> IngestStream:
    """Open ``port`` (or start the emulator) and record it into the trial in the background.

    Raises
    ------
    NotFound, Forbidden
        Unknown trial, or one the caller may not record into.
    Conflict
        The trial is not recording, or another serial session records it.
    InvalidInput
        The port cannot be opened.
    """
    settings = settings or PipelineSettings()
    with transaction(registry.session_factory) as session:
        trial = _trial_for_ingest(session, principal, trial_id)
        if trial.id in registry.running_trials():
            raise Conflict(
                f"trial {trial.label} is already being recorded; stop that session first"
            )
        if len(trial.incisions) >= settings.incisions_per_trial:
            raise Conflict(f"trial {trial.label} already has {len(trial.incisions)} incisions")
        rate = trial.sample_rate_hz
        reference_force_n = trial.reference_force_n
    resources = contextlib.ExitStack()
    device_port = port
    if port == EMULATOR_PORT:
        # The emulated scalpel replays a real reference trial, scaled by the trial's reference
        # force so that its normalised forces are the published ones.
        options = EmulatorOptions(
            protocol=(protocol or Protocol.FRAMED).value,
            rate_hz=round(rate),
            script=reference_data.data_dir() / "forces.csv",
            trial=EMULATOR_REPLAY_TRIAL,
            force_scale=reference_force_n,
        )
        try:
            device_port = resources.enter_context(run_emulator(options)).path
        except EmulatorError as exc:
            raise InvalidInput(f"the emulator could not be started: {exc}") from None
    reader = registry.reader_factory(device_port, protocol=protocol, nominal_rate_hz=rate)
    try:
        reader.open()
    except ScalpelConnectionError as exc:
        resources.close()
        raise InvalidInput(f"{exc}; pick another port from /api/v1/ingest/ports") from None
    try:
        with transaction(registry.session_factory) as session:
            trial = _trial_for_ingest(session, principal, trial_id)
            stream = _new_stream(
                session,
                principal,
                trial,
                stream_id=f"serial-{uuid4().hex[:16]}",
                source=IngestSource.SERIAL,
                settings=settings,
                port=port,
                protocol=protocol.value if protocol else None,
            )
            pipeline = StreamPipeline(stream, trial, registry.hub)
    except BaseException:
        reader.close()
        resources.close()
        raise
    ingest = SerialIngest(
        registry.session_factory,
        pipeline,
        reader,
        on_complete=lambda trial_id: fit_completed_trial(
            registry.session_factory, registry.hub, trial_id
        ),
        on_close=resources.close,
    )
    registry.add_serial(ingest)
    ingest.start()
    return stream


def _status(registry: IngestRegistry, session: Session, stream: IngestStream) -> StreamStatus:
    """The status, with gaps and the trial's incision count loaded (usable after the session)."""
    serial = registry.serial_session(stream.id)
    pipeline = serial.pipeline if serial is not None else registry.pipeline(stream.stream_id)
    live = serial is not None or (pipeline is not None and stream.state is IngestState.RUNNING)
    session.refresh(stream)
    list(stream.gaps)
    return StreamStatus(
        stream=stream,
        live=live,
        rate_hz=pipeline.rate_hz if pipeline is not None and live else None,
        trial_incisions=len(stream.trial.incisions),
    )


def get_status(registry: IngestRegistry, principal: Principal, stream_pk: int) -> StreamStatus:
    """A stream's counters, gaps, warnings and incisions so far."""
    with transaction(registry.session_factory) as session:
        return _status(registry, session, _stream_for(session, principal, stream_pk))


def list_streams(
    registry: IngestRegistry, principal: Principal, *, trial_id: int | None
) -> list[StreamStatus]:
    """Streams the caller may see (the newest 200), optionally of one trial."""
    principal.require_scope("ingest")
    stmt = select(IngestStream).order_by(IngestStream.id.desc()).limit(200)
    if trial_id is not None:
        stmt = stmt.where(IngestStream.trial_id == trial_id)
    with transaction(registry.session_factory) as session:
        visible = [
            s
            for s in session.scalars(stmt)
            if can_read_subject(session, principal, s.trial.subject)
        ]
        return [_status(registry, session, s) for s in visible]


def tare(registry: IngestRegistry, principal: Principal, stream_pk: int) -> StreamStatus:
    """Re-tare a running stream from its next sample."""
    with transaction(registry.session_factory) as session:
        stream = _stream_for(session, principal, stream_pk)
        serial = registry.serial_session(stream.id)
        if serial is not None:
            serial.tare()
        else:
            if stream.state is not IngestState.RUNNING:
                raise Conflict(f"ingest session {stream.id} is {stream.state.value}")
            with registry.stream_lock(stream.stream_id):
                at = 0 if stream.last_seq is None else stream.last_seq + 1
                tares = [*stream.settings.get("tare_seqs", []), at]
                stream.settings = {**stream.settings, "tare_seqs": tares}
                pipeline = registry.pipeline(stream.stream_id)
                if pipeline is not None:
                    pipeline.tare_seqs.append(at)
            logger.info("stream %s re-tared from seq %d", stream.stream_id, at)
        audit.record(session, principal.user, "tare", "ingest_stream", stream.id)
    return get_status(registry, principal, stream_pk)


def stop(registry: IngestRegistry, principal: Principal, stream_pk: int) -> StreamStatus:
    """Stop a stream: a serial session commits and closes its port; a bridge is refused further."""
    with transaction(registry.session_factory) as session:
        stream = _stream_for(session, principal, stream_pk)
        serial = registry.serial_session(stream.id)
        if serial is None:
            with registry.stream_lock(stream.stream_id):
                if stream.state is IngestState.RUNNING:
                    stream.state = IngestState.STOPPED
                    stream.ended_at = utcnow()
                registry.drop_pipeline(stream.stream_id)
        audit.record(session, principal.user, "stop", "ingest_stream", stream.id)
    if serial is not None:
        serial.stop()
    return get_status(registry, principal, stream_pk)


# -- bridge ---------------------------------------------------------------------------------


def authorise_bridge(principal: Principal) -> None:
    """A bridge connection needs a credential with the ``ingest`` scope."""
    principal.require_scope("ingest")


def accept_batch(
    registry: IngestRegistry,
    principal: Principal,
    *,
    stream_id: str,
    trial_id: int,
    first_seq: int,
    samples: Sequence[Row],
    gaps: Sequence[dict[str, Any]] = (),
    device: dict[str, Any] | None = None,
    counters: dict[str, int] | None = None,
) -> BatchAck:
    """Store one bridge batch exactly once; returns after the commit (then it is processed).

    A batch whose (stream_id, first_seq) is stored already is acknowledged as a duplicate
    without touching anything.

    Raises
    ------
    NotFound, Forbidden, Conflict
        Unknown or foreign trial; a stream of another trial, or one that was stopped.
    InvalidInput
        Malformed samples (the batch is not stored).
    """
    if not samples or samples[0][0] != first_seq:
        raise InvalidInput("a batch needs samples, the first one at first_seq")
    with registry.stream_lock(stream_id), transaction(registry.session_factory) as session:
        stream = session.scalar(select(IngestStream).where(IngestStream.stream_id == stream_id))
        if stream is None:
            trial = _trial_for_ingest(session, principal, trial_id)
            stream = _new_stream(
                session,
                principal,
                trial,
                stream_id=stream_id,
                source=IngestSource.BRIDGE,
                settings=registry.default_settings,
                port=(device or {}).get("port"),
                protocol=(device or {}).get("protocol"),
                device=device,
            )
        else:
            _check_stream(session, principal, stream, trial_id)
        stored = session.scalar(
            select(StreamChunk.id).where(
                StreamChunk.stream_id == stream_id, StreamChunk.first_seq == first_seq
            )
        )
        if stored is not None:
            return BatchAck(stream_id, first_seq, len(samples), duplicate=True)
        try:
            validate_rows(samples, stream.last_seq)
        except SampleRowError as exc:
            raise InvalidInput(f"batch at seq {first_seq}: {exc}") from None
        _store_batch(session, stream, samples, gaps, counters)
    for gap in gaps:
        registry.hub.publish(stream.trial_id, {"type": "gap", "trial_id": stream.trial_id, **gap})
    registry.process_soon(stream_id)
    return BatchAck(stream_id, first_seq, len(samples), duplicate=False)


def _store_batch(
    session: Session,
    stream: IngestStream,
    samples: Sequence[Row],
    gaps: Sequence[dict[str, Any]],
    counters: dict[str, int] | None,
) -> None:
    session.add(
        StreamChunk(
            trial_id=stream.trial_id,
            stream_id=stream.stream_id,
            first_seq=samples[0][0],
            n_samples=len(samples),
            samples={"columns": list(ROW_COLUMNS), "rows": list(samples)},
        )
    )
    for gap in gaps:
        session.add(IngestGap(stream_pk=stream.id, **gap))
    stream.samples += len(samples)
    stream.last_seq = samples[-1][0]
    stream.dropped_samples += sum(g["count"] for g in gaps)
    for name, value in (counters or {}).items():
        setattr(stream, name, value)
    stream.updated_at = utcnow()


def _check_stream(
    session: Session, principal: Principal, stream: IngestStream, trial_id: int
) -> None:
    if stream.trial_id != trial_id:
        raise Conflict(f"stream {stream.stream_id} records trial {stream.trial_id}, not {trial_id}")
    if stream.user_id != principal.user.id:
        ensure_can_ingest(session, principal, stream.trial)
    if stream.state in (IngestState.STOPPED, IngestState.FAILED):
        raise Conflict(f"stream {stream.stream_id} was {stream.state.value}; start a new one")


# -- live -----------------------------------------------------------------------------------


def live_snapshot(
    session_factory: sessionmaker[Session], principal: Principal, trial_id: int
) -> dict[str, Any]:
    """The ``hello`` message of a live socket: the trial and its incisions so far.

    Peak and mean are taken over each stored profile up to its last non-zero sample (the
    segmenter pads after the end of a cut with zeros).
    """
    with transaction(session_factory) as session:
        trial = get_trial(session, principal, trial_id)
        incisions = []
        for incision in trial.incisions:
            force = np.asarray(incision.force_n or incision.force_normalised, dtype=float)
            nonzero = np.flatnonzero(force)
            cut = force[: nonzero[-1] + 1] if nonzero.size else force[:1]
            incisions.append(
                {
                    "index": incision.index,
                    "side": incision.side.value,
                    "excision": incision.excision_number,
                    "onset_seq": incision.first_seq,
                    "peak_n": float(cut.max()) if incision.force_n else None,
                    "mean_n": float(cut.mean()) if incision.force_n else None,
                }
            )
        running = session.scalars(
            select(IngestStream.id).where(
                IngestStream.trial_id == trial.id, IngestStream.state == IngestState.RUNNING
            )
        )
        return {
            "type": "hello",
            "trial_id": trial.id,
            "label": trial.label,
            "status": trial.status.value,
            "sample_rate_hz": trial.sample_rate_hz,
            "reference_force_n": trial.reference_force_n,
            "incisions": incisions,
            "running_sessions": list(running),
        }
