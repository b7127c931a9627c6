"""Server-side serial ingest: one background thread reads one port into one trial's stream.

The reading thread polls :class:`~forceskill.instrument.reader.ScalpelReader` (pyserial,
protocol detection, gap detection, reconnect) and feeds every sample to the stream's pipeline
at once (live output). A committer thread stores the raw samples, finished incisions, gaps and
counters every ``flush_interval_s`` or ``flush_samples`` samples, whichever comes first, so a
slow disk (fsync) never delays reading or the live display. After the trial's last incision
both commit, the port is closed and the trial is fitted. A port that sends no valid samples is
reported by the no-data watchdog (:mod:`forceskill.services.ingest.watchdog`) and, if it stays
silent, ends the session as ``failed``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from forceskill.instrument.protocol import Ack, DeviceInfo
from forceskill.instrument.reader import (
    ConnectionEvent,
    Gap,
    Sample,
    ScalpelReader,
)
from forceskill.services.ingest.pipeline import Row, StreamPipeline
from forceskill.services.ingest.watchdog import NoDataWatchdog, WatchdogSettings
from forceskill.storage.base import utcnow
from forceskill.storage.engine import transaction
from forceskill.storage.models_ingest import IngestState, IngestStream

logger = logging.getLogger(__name__)

ReaderFactory = Callable[..., ScalpelReader]


def sample_row(sample: Sample) -> Row:
    """The raw row ``[seq, t_us, active, reference, errors]`` of a reader sample."""
    errors = int(sample.active_errors) | int(sample.reference_errors) << 4
    return [sample.seq, sample.device_time_us, sample.active, sample.reference, errors]


class SerialIngest:
    """Read a serial port into a stream until stopped or the trial is complete.

    Parameters
    ----------
    session_factory : sessionmaker
        Opens the short transactions of each flush.
    pipeline : StreamPipeline
        The stream's processing state.
    reader : ScalpelReader
        The open reader; the thread closes it when it ends.
    on_complete : callable
        Called with the trial id once the completing flush is committed (fits the trial).
    on_close : callable
        Called after the reader is closed (stops an emulator started for the session).
    flush_interval_s, flush_samples : float, int
        Durability cadence: commit at least this often / every this many samples.
    watchdog : WatchdogSettings
        When a port without valid samples is warned about and given up on.
    """

    def __init__(
        self,
        session_factory: sessionmaker[Session],
        pipeline: StreamPipeline,
        reader: ScalpelReader,
        *,
        on_complete: Callable[[int], None],
        on_close: Callable[[], object] = lambda: None,
        flush_interval_s: float = 0.1,
        flush_samples: int = 500,
        watchdog: WatchdogSettings | None = None,
    ) -> None:
        self.session_factory = session_factory
        self.pipeline = pipeline
        self.on_complete = on_complete
        self.on_close = on_close
        self.flush_interval_s = flush_interval_s
        self.flush_samples = flush_samples
        self._reader = reader
        self._watchdog = NoDataWatchdog(reader.port, watchdog)
        self._stop = threading.Event()
        self._tare = threading.Event()
        self._reading_done = threading.Event()
        self._flush_now = threading.Event()
        self._pipeline_lock = threading.Lock()
        self._thread = threading.Thread(
            target=self._run, name=f"ingest-{pipeline.stream_id}", daemon=True
        )
        self._committer = threading.Thread(
            target=self._commit_loop, name=f"commit-{pipeline.stream_id}", daemon=True
        )
        self._commit_error: BaseException | None = None
        self._device: dict[str, Any] = {}
        self._stop_reason: str | None = None
        self._touched = time.monotonic()

    @property
    def stream_pk(self) -> int:
        return self.pipeline.stream_pk

    @property
    def bytes_read(self) -> int:
        """Bytes read from the port so far."""
        return self._reader.stats.bytes_read

    @property
    def trial_id(self) -> int:
        return self.pipeline.trial_id

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    @property
    def last_active(self) -> float:
        """Monotonic time of the last sign of someone at the station: the start, a force
        beyond the rest band or a live viewer (:mod:`forceskill.services.ingest.abandon`)."""
        return max(self.pipeline.last_active, self._touched)

    def touch(self) -> None:
        """Note activity now (someone watches the session)."""
        self._touched = time.monotonic()

    def start(self) -> None:
        """Start the threads (the reader is open already)."""
        self._committer.start()
        self._thread.start()

    def stop(self, timeout: float = 5.0, reason: str | None = None) -> None:
        """Ask the thread to commit what it has and end; waits up to ``timeout`` seconds.

        ``reason`` (the server's stop of an abandoned session) is stored as the stream's
        ``error`` and sent with ``ingest_ended``, so the pages can say why it stopped.
        """
        if reason is not None and self._stop_reason is None:
            self._stop_reason = reason
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def tare(self) -> int:
        """Re-tare from the next sample if the live force allows it (see
        :meth:`StreamPipeline.check_tare`); the reading thread then sends the device its ``t``
        (the firmware's baseline; an emulator waiting for the tare starts its trial).
        Returns the sequence number the tare applies from.

        Raises
        ------
        TareRefused
            The blade is pressed or the force moves; nothing is recorded or sent.
        """
        with self._pipeline_lock:
            at = self.pipeline.request_tare()
        self._tare.set()
        return at

    def _run(self) -> None:
        state = IngestState.STOPPED
        error: str | None = None
        try:
            state, error = self._loop()
        except Exception as exc:  # the thread must record why it ended
            logger.exception("serial ingest of %s failed", self._reader.port)
            state, error = IngestState.FAILED, f"{type(exc).__name__}: {exc}"
        finally:
            self._reader.close()
            self.on_close()
            self._reading_done.set()
            self._flush_now.set()
            self._committer.join()
            if self._commit_error is not None and error is None:
                state = IngestState.FAILED
                error = f"{type(self._commit_error).__name__}: {self._commit_error}"
            if state is IngestState.STOPPED and error is None:
                error = self._stop_reason
            self._finish(state, error)
        if state is IngestState.COMPLETE:
            self.on_complete(self.pipeline.trial_id)

    def _loop(self) -> tuple[IngestState, str | None]:
        """Read and process until stopped, complete or given up; the committer stores behind."""
        last_signal = time.monotonic()
        unsignalled = 0
        while not self._stop.is_set():
            if self._tare.is_set():
                self._tare.clear()
                self._reader.tare()
            events = self._reader.poll(0.02)
            if any(isinstance(event, Sample) for event in events):
                self._watchdog.valid_samples()
            else:
                verdict = self._watchdog.check(
                    self._reader.bytes_since_sample, self._reader.requested_protocol
                )
                if verdict is not None and verdict.fail:
                    return IngestState.FAILED, verdict.message
                if verdict is not None:
                    self._no_data(verdict.received, verdict.message)
            with self._pipeline_lock:
                rows: list[Row] = []
                for event in events:
                    if isinstance(event, Sample):
                        rows.append(sample_row(event))
                        continue
                    self.pipeline.feed_rows(rows)
                    unsignalled += len(rows)
                    rows = []
                    self._on_event(event)
                self.pipeline.feed_rows(rows)
                unsignalled += len(rows)
                complete = self.pipeline.complete
            now = time.monotonic()
            if now - last_signal >= self.flush_interval_s or unsignalled >= self.flush_samples:
                self._flush_now.set()
                last_signal, unsignalled = now, 0
            if complete:
                return IngestState.COMPLETE, None
            if self._commit_error is not None:
                raise RuntimeError("storing the stream failed; see the log") from self._commit_error
        return IngestState.STOPPED, None

    def _no_data(self, received: str, message: str) -> None:
        """Store and push the watchdog's warning (live: ``code``, ``port``, ``received``)."""
        with self._pipeline_lock:
            self.pipeline.warn(
                "no_data",
                message,
                code="no_data",
                port=self._reader.port,
                received=received,
            )

    def _commit_loop(self) -> None:
        """Store what the reading thread processed, until it is done and all is stored."""
        try:
            while True:
                self._flush_now.wait(self.flush_interval_s)
                self._flush_now.clear()
                done = self._reading_done.is_set()
                with self._pipeline_lock:
                    pending = self.pipeline.take_pending()
                    counters = self._counters()
                with transaction(self.session_factory) as session:
                    completed = self.pipeline.write(session, pending, counters).completed
                if completed:
                    self.pipeline.announce_completion()
                if done:
                    return
        except Exception as exc:  # reported by the reading thread and in the stream's error
            logger.exception("storing stream %s failed", self.pipeline.stream_id)
            self._commit_error = exc

    def _on_event(self, event: Gap | ConnectionEvent | DeviceInfo | Ack) -> None:
        if isinstance(event, Gap):
            self.pipeline.add_gap(
                event.first_missing, event.count, event.reason.value, event.estimated
            )
        elif isinstance(event, ConnectionEvent):
            self.pipeline.publish(
                {"type": "connection", "kind": event.kind, "detail": event.detail}
            )
        elif isinstance(event, DeviceInfo):
            self._device = {
                "device_serial": event.serial_number,
                "firmware_version": event.firmware_version,
            }

    def _counters(self) -> dict[str, Any]:
        stats = self._reader.stats
        return {
            "protocol": stats.protocol.value if stats.protocol else None,
            "crc_errors": stats.crc_errors,
            "malformed": stats.malformed,
            "garbage_bytes": stats.garbage_bytes,
            "reconnects": stats.reconnects,
            **self._device,
        }

    def _finish(self, state: IngestState, error: str | None) -> None:
        try:
            with transaction(self.session_factory) as session:
                stream = session.get(IngestStream, self.stream_pk)
                assert stream is not None
                for name, value in self._counters().items():
                    setattr(stream, name, value)
                if stream.state is IngestState.RUNNING:
                    stream.state = state
                    stream.ended_at = utcnow()
                stream.error = error
        except Exception:
            logger.exception("could not record the end of stream %s", self.pipeline.stream_id)
        self.pipeline.publish({"type": "ingest_ended", "state": state.value, "error": error})
