"""The ingest registry: running serial sessions, bridge pipelines and their processing worker.

One :class:`IngestRegistry` per server process (on ``app.state``). Bridge batches are stored
first (:mod:`forceskill.services.ingest.bridge`); one worker thread then processes each stream's
stored chunks in order. A stream whose processing fails is marked ``failed`` with the reason
and ends (``ingest_ended``), instead of being retried or left to stall.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterable, Iterator

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from forceskill.instrument.reader import ScalpelReader
from forceskill.services.errors import InvalidInput
from forceskill.services.ingest.live import LiveHub
from forceskill.services.ingest.pipeline import PipelineSettings, StreamPipeline
from forceskill.services.ingest.serial import ReaderFactory, SerialIngest
from forceskill.services.ingest.watchdog import WatchdogSettings
from forceskill.storage.base import utcnow
from forceskill.storage.engine import transaction
from forceskill.storage.models import IngestState, IngestStream, StreamChunk, Trial, TrialStatus

logger = logging.getLogger(__name__)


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
    watchdog : WatchdogSettings
        The no-data watchdog of serial sessions.
    identify_timeout_s : float
        How long a serial session waits for the firmware's info reply when it starts.
    extra_ports : iterable of str
        Device paths (glob patterns) an operator allows beyond this machine's serial ports
        (``FORCESKILL_SERIAL_PORTS``; tests allow pseudo-terminals, ``/dev/pts/*``).
    """

    def __init__(
        self,
        session_factory: sessionmaker[Session],
        hub: LiveHub,
        *,
        reader_factory: ReaderFactory = ScalpelReader,
        default_settings: PipelineSettings | None = None,
        chunks_per_step: int = 5,
        watchdog: WatchdogSettings | None = None,
        identify_timeout_s: float = 1.0,
        extra_ports: Iterable[str] = (),
    ) -> None:
        self.session_factory = session_factory
        self.hub = hub
        self.reader_factory = reader_factory
        self.default_settings = default_settings or PipelineSettings()
        self.chunks_per_step = chunks_per_step
        self.watchdog = watchdog or WatchdogSettings()
        self.identify_timeout_s = identify_timeout_s
        self.extra_ports = frozenset(extra_ports)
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
            except Exception as exc:
                logger.exception("processing stream %s failed; it is stopped", stream_id)
                self.drop_pipeline(stream_id)
                self._fail(stream_id, f"processing failed: {type(exc).__name__}: {exc}")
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

    def _fail(self, stream_id: str, error: str) -> None:
        """Record why a stream's processing failed, end it, and tell its live clients."""
        trial_id = None
        try:
            with transaction(self.session_factory) as session:
                stream = session.scalar(
                    select(IngestStream).where(IngestStream.stream_id == stream_id)
                )
                if stream is None:
                    return
                trial_id = stream.trial_id
                stream.state = IngestState.FAILED
                stream.error = error[:2000]
                stream.ended_at = utcnow()
        except Exception:
            logger.exception("could not record the failure of stream %s", stream_id)
        if trial_id is not None:
            message = {"type": "ingest_ended", "state": "failed", "error": error[:2000]}
            self.hub.publish(trial_id, {**message, "trial_id": trial_id})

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
        from forceskill.services.assessment import fitting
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
