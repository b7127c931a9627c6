"""The ingest registry: running serial sessions, bridge pipelines and their processing worker.

One :class:`IngestRegistry` per server process (on ``app.state``). Bridge batches are stored
first (:mod:`forceskill.services.ingest.bridge`), by whichever process the bridge reaches; one
worker thread per process then analyses each stream's stored chunks in order, while it holds
the stream's lease (:mod:`forceskill.services.ingest.lease`), so one process analyses a stream
at a time and another takes over when the holder dies. A stream whose processing fails is
marked ``failed`` with the reason and ends (``ingest_ended``), instead of being retried or
left to stall.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from datetime import timedelta

from sqlalchemy import or_, select
from sqlalchemy.orm import Session, sessionmaker

from forceskill.instrument.reader import ScalpelReader
from forceskill.instrument.sample_block import decode_block
from forceskill.services.accounts import audit
from forceskill.services.errors import (
    Conflict,
    InvalidInput,
    ServiceUnavailable,
    TooManyRequests,
)
from forceskill.services.ingest import lease
from forceskill.services.ingest.abandon import AbandonWatch
from forceskill.services.ingest.live import LiveHub
from forceskill.services.ingest.pipeline import PipelineSettings, StreamPipeline
from forceskill.services.ingest.serial import ReaderFactory, SerialIngest
from forceskill.services.ingest.watchdog import WatchdogSettings
from forceskill.storage.base import utcnow
from forceskill.storage.engine import read_transaction, transaction
from forceskill.storage.models import StreamChunk, Trial, TrialStatus
from forceskill.storage.models_ingest import IngestLease, IngestSource, IngestState, IngestStream

logger = logging.getLogger(__name__)

SWEEP_LIMIT = 100
"""Most streams one sweep queues; the next sweep (``sweep_s`` later) queues the rest."""


class IngestRegistry:
    """Running serial sessions, bridge pipelines and their processing worker (one a process).

    Bridge batches are acknowledged once stored; a single worker thread then processes the
    stored chunks of each stream in order (calibration, drift, segmentation, incisions), with
    the database as its queue: memory stays bounded however far processing falls behind. It
    processes a stream only under the stream's lease; a pipeline kept in memory is used only
    while the stored ``processed_seq`` is still where it left it, otherwise (another process
    analysed meanwhile, or a restart) the state is rebuilt from the stored chunks.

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
    lease_s : float
        How long a stream's lease lasts unrenewed (how long a dead holder's streams wait).
    retry_s : float
        Shortest wait before a stream whose lease another process holds is looked at again
        (otherwise: when that lease runs out). If its analysis moved meanwhile, the holder
        is alive and the stream is left to it, so two live processes never pass it back
        and forth.
    sweep_s : float
        How often the worker looks for streams left unanalysed by a dead process (stored
        chunks beyond ``processed_seq``, no activity for ``lease_s``, lease free or expired).
    flush_interval_s : float
        Shortest time between two writes of a caught-up stream's analysis: batches are
        analysed (and pushed live) as they arrive, but their results are written together,
        so the stream row that storing batches also locks is written less often.
    max_emulators, max_emulators_per_user : int
        Emulated scalpels (a ``scalpel-emu`` process each) this process runs at once, in all
        and for one account (``FORCESKILL_MAX_EMULATORS``, ``..._PER_USER``).
    emulator_speed : float
        Times faster than real time the emulators stream (``FORCESKILL_EMULATOR_SPEED``).
    abandoned_after_s : float
        Seconds without a live viewer and without activity after which a serial session is
        stopped by the server (``FORCESKILL_ABANDONED_AFTER_S``; :mod:`.abandon`).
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
        lease_s: float = lease.LEASE_SECONDS,
        retry_s: float = 0.5,
        sweep_s: float = 2.0,
        flush_interval_s: float = 0.1,
        max_emulators: int = 4,
        max_emulators_per_user: int = 1,
        emulator_speed: float = 1.0,
        abandoned_after_s: float = 600.0,
    ) -> None:
        if not 0 < retry_s < lease_s or sweep_s <= 0:
            raise ValueError("need 0 < retry_s < lease_s and sweep_s > 0")
        self.session_factory = session_factory
        self.hub = hub
        self.reader_factory = reader_factory
        self.default_settings = default_settings or PipelineSettings()
        self.chunks_per_step = chunks_per_step
        self.watchdog = watchdog or WatchdogSettings()
        self.identify_timeout_s = identify_timeout_s
        self.extra_ports = frozenset(extra_ports)
        self.lease_s = lease_s
        self.retry_s = retry_s
        self.sweep_s = sweep_s
        self.flush_interval_s = flush_interval_s
        self.max_emulators = max_emulators
        self.max_emulators_per_user = max_emulators_per_user
        self.emulator_speed = emulator_speed
        self._emulators: list[EmulatorSlot] = []
        self.owner = lease.new_owner()
        self._lock = threading.Lock()
        self._serial: dict[int, SerialIngest] = {}
        self._pipelines: dict[str, StreamPipeline] = {}
        self._stream_locks: dict[str, threading.Lock] = {}
        self._workers: list[threading.Thread] = []
        self._dirty: set[str] = set()
        self._retry: dict[str, float] = {}  # stream -> monotonic time to look at it again
        self._flushed_at: dict[str, float] = {}  # stream -> monotonic time of its last flush
        self._held: dict[str, float] = {}  # stream -> monotonic time its lease is re-taken by
        self._waiting: dict[str, int | None] = {}  # stream -> processed_seq its holder was at
        self._wake = threading.Condition(self._lock)
        self._busy = False
        self._closed = False
        self._processor: threading.Thread | None = None
        self.abandon_watch = AbandonWatch(
            self.serial_sessions, hub, session_factory, after_s=abandoned_after_s
        )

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

    def serial_sessions(self) -> list[SerialIngest]:
        """The serial sessions running now."""
        with self._lock:
            return [s for s in self._serial.values() if s.running]

    def running_trials(self) -> set[int]:
        with self._lock:
            return {s.pipeline.trial_id for s in self._serial.values() if s.running}

    def pipeline(self, stream_id: str) -> StreamPipeline | None:
        with self._lock:
            return self._pipelines.get(stream_id)

    def drop_pipeline(self, stream_id: str) -> None:
        with self._lock:
            self._pipelines.pop(stream_id, None)
            self._held.pop(stream_id, None)

    def _lease_held(self, stream_id: str) -> bool:
        """Whether this process took the stream's lease less than half a lease ago and has
        not released it: its next step reads without renewing it (no write, so no commit
        stands between a stored batch and its live push). Only a hint: every flush checks the
        lease row itself (:func:`lease.holds`)."""
        with self._lock:
            return time.monotonic() < self._held.get(stream_id, 0.0)

    def _note_lease(self, stream_id: str, held: bool) -> None:
        """Remember that the lease was just taken or renewed (``held``) or released."""
        with self._lock:
            if held:
                self._held[stream_id] = time.monotonic() + self.lease_s / 2
            else:
                self._held.pop(stream_id, None)

    def add_serial(self, ingest: SerialIngest) -> None:
        with self._lock:
            self._serial = {k: v for k, v in self._serial.items() if v.running}
            self._serial[ingest.stream_pk] = ingest
        self.abandon_watch.start()

    def reserve_emulator(self, user_id: int) -> EmulatorSlot:
        """Reserve a place for one more emulated scalpel of ``user_id``, before its process
        is started; :meth:`release_emulator` frees it once the process has ended.

        Raises
        ------
        Conflict
            The account runs ``max_emulators_per_user`` already (the message names them).
        TooManyRequests
            This process runs ``max_emulators`` already.
        """
        with self._lock:
            mine = [slot for slot in self._emulators if slot.user_id == user_id]
            running = [{"session_id": s.stream_pk, "trial_id": s.trial_id} for s in mine]
            if len(mine) >= self.max_emulators_per_user:
                names = ", ".join(f"session {s.stream_pk}" for s in mine if s.stream_pk)
                raise Conflict(
                    f"you run {len(mine)} emulated scalpel(s), the most one account may "
                    f"(FORCESKILL_MAX_EMULATORS_PER_USER={self.max_emulators_per_user}); "
                    f"stop {names or 'it'} first",
                    details={
                        "setting": "FORCESKILL_MAX_EMULATORS_PER_USER",
                        "limit": self.max_emulators_per_user,
                        "running": running,
                    },
                )
            if len(self._emulators) >= self.max_emulators:
                raise TooManyRequests(
                    f"the server runs {len(self._emulators)} emulated scalpels, its most "
                    f"(FORCESKILL_MAX_EMULATORS={self.max_emulators}); try again once one ends",
                    details={
                        "setting": "FORCESKILL_MAX_EMULATORS",
                        "limit": self.max_emulators,
                        "running": running,
                    },
                )
            slot = EmulatorSlot(user_id)
            self._emulators.append(slot)
            return slot

    def release_emulator(self, slot: EmulatorSlot) -> None:
        """Free an emulator's place (its process has ended, or it never started)."""
        with self._lock:
            self._emulators = [s for s in self._emulators if s is not slot]

    # -- bridge processing -----------------------------------------------------------------

    def process_soon(self, stream_id: str) -> None:
        """Have the worker process the stream's stored, unprocessed chunks."""
        with self._lock:
            if self._closed:
                return
            self._dirty.add(stream_id)
        self.start_worker()

    def recover(self, *, keep_sweeping: bool = False) -> int:
        """On start: queue every bridge stream with stored chunks beyond ``processed_seq`` at
        once, and start the worker if there is any (or ``keep_sweeping``: several processes
        share the database, so a peer may die later); returns how many were queued.

        No quiet period is waited for, and a lease still held is queued too: a process that
        has just started holds no lease, so a held one is a dead predecessor's (its stream is
        taken when the lease runs out) or a live peer's (left to it once its analysis moves).
        """
        try:
            queued = self._sweep(quiet_s=None)
        except Exception:
            logger.exception("looking for unanalysed streams on start failed; the worker retries")
            queued, keep_sweeping = 0, True
        if queued or keep_sweeping:
            self.start_worker()
        return queued

    def end_orphaned_serial(self) -> int:
        """On start of the only server process: end the serial streams a previous process left
        ``running`` (it died: nothing reads their port any more) as ``stopped``, their samples
        kept and the stop audited by the system; returns how many.

        Only without peers (no broker): with several processes, another one may be reading
        such a port now.
        """
        with self._lock:
            mine = set(self._serial)
        running = [
            IngestStream.source == IngestSource.SERIAL,
            IngestStream.state == IngestState.RUNNING,
            IngestStream.id.not_in(mine),
        ]
        with read_transaction(self.session_factory) as session:
            if session.scalar(select(IngestStream.id).where(*running).limit(1)) is None:
                return 0  # the usual start: nothing to write
        with transaction(self.session_factory) as session:
            left = list(session.scalars(select(IngestStream).where(*running)))
            for stream in left:
                stream.state = IngestState.STOPPED
                stream.ended_at = utcnow()
                stream.error = "stopped: the server restarted while it recorded; resume the trial"
                audit.record(
                    session, None, "stop", "ingest_stream", stream.id, reason="server_restart"
                )
        if left:
            logger.info("ended %d serial sessions a previous server process left", len(left))
        return len(left)

    def start_worker(self) -> None:
        """Start the processing worker if it is not running (the first stored batch or
        :meth:`recover` does); from then on it also sweeps up streams a dead process left
        unanalysed."""
        with self._lock:
            if self._closed:
                return
            if self._processor is None:
                self._processor = threading.Thread(
                    target=self._process_loop, name="ingest-processor", daemon=True
                )
                self._processor.start()
            self._wake.notify()

    def drain(self, timeout: float) -> bool:
        """Wait until this process has nothing left to process (no stream waiting for its
        lease either); False if ``timeout`` passed first."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while self._dirty or self._busy or self._retry:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._wake.wait(min(remaining, 0.1))
        return True

    def _next_stream(self, next_sweep: float) -> str | None:
        """Wait for a stream to process (None: time to sweep); raises ``_Closed`` on close."""
        with self._lock:
            while True:
                if self._closed:
                    raise _Closed
                now = time.monotonic()
                for stream_id, due in list(self._retry.items()):
                    if due <= now:
                        del self._retry[stream_id]
                        self._dirty.add(stream_id)
                if self._dirty:
                    self._busy = True
                    return self._dirty.pop()
                if now >= next_sweep:
                    self._busy = True
                    return None
                self._wake.wait(min([next_sweep, *self._retry.values()]) - now)

    def _process_loop(self) -> None:
        next_sweep = time.monotonic() + self.sweep_s
        while True:
            try:
                stream_id = self._next_stream(next_sweep)
            except _Closed:
                return
            retry_in: float | None = None
            try:
                if stream_id is None:
                    self._sweep(quiet_s=self.lease_s)
                    next_sweep = time.monotonic() + self.sweep_s
                else:
                    retry_in = self._process_step(stream_id)
            except Exception as exc:
                if stream_id is None:
                    logger.exception("looking for unanalysed streams failed")
                else:
                    logger.exception("processing stream %s failed; it is stopped", stream_id)
                    self.drop_pipeline(stream_id)
                    self._fail(stream_id, f"processing failed: {type(exc).__name__}: {exc}")
            with self._lock:
                if stream_id is not None and retry_in == 0.0:
                    self._dirty.add(stream_id)
                elif stream_id is not None and retry_in is not None:
                    self._retry[stream_id] = time.monotonic() + retry_in
                self._busy = False
                self._wake.notify_all()

    def _process_step(self, stream_id: str) -> float | None:
        """Process up to ``chunks_per_step`` chunks under the stream's lease; returns 0 if more
        are waiting, the seconds after which to look again (another process holds the lease,
        or the analysis is written at ``flush_interval_s``), or None when the stream is caught
        up and written (or ended).

        The lease is taken, the stream read again under it, and the chunks read in one short
        transaction (a read-only one while this process took the lease less than half a lease
        ago: no commit then delays the live push); they are processed outside any transaction;
        the flush first locks the lease row and checks that it still names this process
        (whatever the clocks say, another process that took the lease over has put its own
        name there), then writes, renews the lease or releases it when nothing more is
        stored, and commits.
        """
        with self._lock:
            waited, seen = stream_id in self._waiting, self._waiting.pop(stream_id, None)
        held = self._lease_held(stream_id)
        release = False
        with (read_transaction if held else transaction)(self.session_factory) as session:
            stream = session.scalar(select(IngestStream).where(IngestStream.stream_id == stream_id))
            if stream is None or stream.state not in (IngestState.RUNNING, IngestState.COMPLETE):
                self.drop_pipeline(stream_id)
                return None
            if stream.last_seq is None or stream.processed_seq == stream.last_seq:
                return None
            if not held and not lease.take(session, stream.id, self.owner, self.lease_s):
                if waited and seen != stream.processed_seq:
                    return None  # its holder is alive and analysing it
                return self._wait_for_holder(session, stream)
            # read again: the previous holder may have committed more between the read above
            # and the take (on PostgreSQL the take waits for its commit, then wins)
            session.refresh(stream)
            pipeline = self._resumed_pipeline(session, stream)
            after = -1 if pipeline.last_seq is None else pipeline.last_seq
            batches = list(
                session.scalars(
                    select(StreamChunk.block)
                    .where(
                        StreamChunk.stream_id == stream_id,
                        StreamChunk.first_seq > after,
                    )
                    .order_by(StreamChunk.first_seq)
                    .limit(self.chunks_per_step + 1)
                )
            )
            release = not batches and pipeline.last_seq == pipeline.stored_seq
            if release and not held:
                lease.extend(session, stream.id, self.owner, None)
        if release and held:
            with transaction(self.session_factory) as session:
                lease.extend(session, pipeline.stream_pk, self.owner, None)
        if release:
            self._note_lease(stream_id, False)
            return None
        if not held:
            self._note_lease(stream_id, True)  # taken, and committed now
        for block in batches[: self.chunks_per_step]:
            pipeline.feed(decode_block(block), store=False)
        more = len(batches) > self.chunks_per_step
        caught_up = batches and not more and not pipeline.complete
        if caught_up and (wait := self._flush_wait(stream_id)) > 0:
            return wait  # analysed and pushed live; written with what comes next
        with transaction(self.session_factory) as session:
            lease.recomputable_commit(session)
            if not lease.holds(session, pipeline.stream_pk, self.owner):
                logger.warning("stream %s: its lease passed on while processing", stream_id)
                self.drop_pipeline(stream_id)
                return None
            completed = pipeline.flush(session).completed
            lease.extend(session, pipeline.stream_pk, self.owner, self.lease_s if more else None)
        self._note_lease(stream_id, more)
        with self._lock:
            if more:
                self._flushed_at[stream_id] = time.monotonic()
            else:
                self._flushed_at.pop(stream_id, None)
        if completed:
            pipeline.announce_completion()
            self.fit_in_background(pipeline.trial_id)
        return 0.0 if more else None

    def _wait_for_holder(self, session: Session, stream: IngestStream) -> float:
        """Note where the holder's analysis stands; returns when to look again (its lease's
        end, within ``retry_s`` .. ``lease_s``)."""
        with self._lock:
            self._waiting[stream.stream_id] = stream.processed_seq
        expires = lease.expiry(session, stream.id)
        left = 0.0 if expires is None else (expires - utcnow()).total_seconds()
        return min(max(left, self.retry_s), self.lease_s)

    def _flush_wait(self, stream_id: str) -> float:
        """Seconds until a caught-up stream's analysis is due to be written (0: now)."""
        with self._lock:
            last = self._flushed_at.setdefault(stream_id, time.monotonic())
        return max(0.0, last + self.flush_interval_s - time.monotonic())

    def _resumed_pipeline(self, session: Session, stream: IngestStream) -> StreamPipeline:
        """This process's pipeline of the stream if the stored state is where it left it,
        else one rebuilt from the stored chunks up to ``processed_seq`` (its tares included)."""
        pipeline = self.pipeline(stream.stream_id)
        if pipeline is None or pipeline.stored_seq != stream.processed_seq:
            pipeline = StreamPipeline(stream, stream.trial, self.hub)
            replayed = pipeline.replay(session)
            if replayed:
                logger.info("stream %s: state rebuilt from %d samples", stream.stream_id, replayed)
            with self._lock:
                self._pipelines[stream.stream_id] = pipeline
        pipeline.adopt_tares(stream.settings.get("tare_seqs", []))
        return pipeline

    def _sweep(self, quiet_s: float | None) -> int:
        """Queue bridge streams a dead process left unanalysed (chunks stored beyond
        ``processed_seq``); returns how many. With ``quiet_s`` (the worker's sweep) only those
        with nothing stored or processed for that long and their lease free or expired, so a
        live peer's stream between two batches is left to it; None (on start): all of them."""
        now = utcnow()
        conditions = [
            IngestStream.source == IngestSource.BRIDGE,
            IngestStream.state.in_((IngestState.RUNNING, IngestState.COMPLETE)),
            IngestStream.last_seq.is_not(None),
            or_(
                IngestStream.processed_seq.is_(None),
                IngestStream.processed_seq < IngestStream.last_seq,
            ),
        ]
        if quiet_s is not None:
            conditions += [
                IngestStream.updated_at < now - timedelta(seconds=quiet_s),
                or_(IngestLease.owner.is_(None), IngestLease.expires_at < now),
            ]
        with read_transaction(self.session_factory) as session:
            orphans = list(
                session.scalars(
                    select(IngestStream.stream_id)
                    .join(IngestLease, IngestLease.stream_pk == IngestStream.id)
                    .where(*conditions)
                    .order_by(IngestStream.id)
                    .limit(SWEEP_LIMIT)
                )
            )
        if orphans:
            logger.info("taking over %d unanalysed streams", len(orphans))
            with self._lock:
                self._dirty.update(orphans)
        return len(orphans)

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
        """Stop serial sessions (each commits what it has), finish processing, then wait for
        the processor and the fits together for at most ``timeout``.

        A thread still running then is left: a fit's job is durable, so a worker runs it (or
        queues it again once its heartbeat is stale), and stored batches are processed by the
        next process; only a fit's live announcement from here is lost.
        """
        self.abandon_watch.close(timeout)
        with self._lock:
            sessions = list(self._serial.values())
        for ingest in sessions:
            ingest.stop(timeout)
        self.drain(timeout)
        with self._lock:
            self._closed = True
            self._wake.notify_all()
            threads = [t for t in (self._processor, *self._workers) if t is not None]
        deadline = time.monotonic() + timeout
        for thread in threads:
            thread.join(max(0.0, deadline - time.monotonic()))
        waiting = [t.name for t in threads if t.is_alive()]
        if waiting:
            logger.warning(
                "stopped waiting for %s: their work stays stored (queued jobs, stored batches) "
                "for a worker or the next start",
                waiting,
            )


@dataclass(eq=False)
class EmulatorSlot:
    """A running (or starting) emulated scalpel: whose, and its stream once it has one."""

    user_id: int
    stream_pk: int | None = None
    trial_id: int | None = None


class _Closed(Exception):
    """The registry closed while its worker waited."""


FIT_WAIT_S = 900.0
"""How long the completion of a trial waits for its fit job before reporting a fit error."""


def fit_completed_trial(
    session_factory: sessionmaker[Session], hub: LiveHub, trial_id: int
) -> None:
    """Fit a complete trial as a job (once per trial, reference and incisions), wait for it
    and publish the outcome on the live hub.

    The reference model is computed before any transaction and stored in its own short one;
    the job worker computes the fit outside any transaction (without a job runtime, this
    thread runs the job itself).
    """
    try:
        from forceskill.services.assessment import fitting
        from forceskill.services.jobs.awaiting import await_job
        from forceskill.services.jobs.fit_jobs import submit_trial_fit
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
            job_id = submit_trial_fit(session, trial, None).id
        job = await_job(session_factory, job_id, timeout_s=FIT_WAIT_S)
        if job.result is None:
            raise InvalidInput(job.error or "the fit failed")
        fit_id = int(job.result["model_fit_id"])
    except (InvalidInput, ServiceUnavailable) as exc:  # a bad fit, or the broker is down
        logger.warning("trial %d was not fitted: %s", trial_id, exc.message)
        hub.publish(trial_id, {"type": "fit_failed", "trial_id": trial_id, "message": exc.message})
        return
    except Exception:
        logger.exception("fitting trial %d failed", trial_id)
        hub.publish(trial_id, {"type": "fit_failed", "trial_id": trial_id, "message": "fit error"})
        return
    logger.info("trial %d fitted (model fit %d)", trial_id, fit_id)
    hub.publish(trial_id, {"type": "fitted", "trial_id": trial_id, "model_fit_id": fit_id})
