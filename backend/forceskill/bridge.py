"""``forceskill bridge``: read a scalpel on this computer and stream it to a forceskill server.

A reader thread polls the serial port (:class:`~forceskill.instrument.reader.ScalpelReader`:
protocol detection, gaps, reconnect) and cuts the samples into batches, rows ``[seq, t_us,
active, reference, errors]``, sent as binary messages (a JSON header and the samples as one
block: ``services.ingest.bridge.binary_batch``). A batch is sealed when it holds
``batch_samples`` samples, or when its first sample is ``max_delay_s`` old and the batch before
it has been acknowledged: while the server commits one batch, the samples that arrive gather
into the next one instead of queueing as many small batches behind a commit each (a server
slower than ``max_delay_s`` per commit would otherwise fall behind without end, and every sample
with it). A batch never changes once sealed, so it is identified by ``(stream_id, first_seq)``.
Sealed batches stay in a bounded buffer until the server acknowledges them (it acknowledges only
after committing); after a disconnect they are all sent again, oldest first, and the server
stores each exactly once. If the server stays away so long that the buffer is full, the oldest
batch is dropped and reported to the server as a gap (reason ``bridge_overflow``), never
silently. A gap the reader reports seals the open batch, so each gap travels with the batch that
follows it.

Failover: ``--server`` may name up to eight servers of one site (``URL1,URL2``, each API process
of a scaled-out deployment on one database). The bridge streams to one at a time; when it is
refused or the connection drops it moves to the next, straight away, and sleeps a back-off
(0.1 s doubling to 5 s) only after a whole round of them failed. Every batch not yet
acknowledged is sent again to the new server, which acknowledges what another server stored
already as a duplicate, so each sample is stored once whichever server stored it.

The token goes in the ``Authorization`` header, never in the URL. When the server refuses the
bridge (an ``error`` message, or a close code 4400-4499: e.g. 4401 "token revoked" when the
token is revoked while streaming) the bridge reports why and stops; it never resends then.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import threading
import time
import urllib.error
import urllib.request
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit, urlunsplit
from uuid import uuid4

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI

from forceskill.instrument.protocol import Protocol
from forceskill.instrument.reader import Gap, Sample, ScalpelReader
from forceskill.instrument.sample_block import block_from_rows
from forceskill.services.ingest.bridge import MAX_BATCH_SAMPLES, MAX_MESSAGE_BYTES, binary_batch

logger = logging.getLogger(__name__)

BRIDGE_PATH = "/api/v1/ingest/bridge"

ReaderFactory = Callable[..., ScalpelReader]

MAX_SERVERS = 8
"""Most servers ``--server`` may list."""


class BridgeError(RuntimeError):
    """The server refused the bridge (bad token, foreign trial, invalid batch): do not retry."""


def _raise_if_refused(closed: ConnectionClosed) -> None:
    """A close code 4400-4499 is the server's refusal (e.g. 4401 "token revoked"): final."""
    frame = closed.rcvd
    if frame is not None and 4400 <= frame.code < 4500:
        raise BridgeError(f"server refused: {frame.reason or frame.code}") from closed


class BridgeOptionsError(ValueError):
    """A bridge option is unusable, with what to pass instead."""


def bridge_url(server: str) -> str:
    """The WebSocket URL of the bridge endpoint for a server's base URL (http(s) or ws(s))."""
    parts = urlsplit(server)
    scheme = {"http": "ws", "https": "wss", "ws": "ws", "wss": "wss"}.get(parts.scheme)
    if scheme is None or not parts.netloc:
        raise BridgeOptionsError(f"--server must look like http://host:8000, not {server!r}")
    return urlunsplit((scheme, parts.netloc, parts.path.rstrip("/") + BRIDGE_PATH, "", ""))


def server_list(servers: str | Sequence[str]) -> list[str]:
    """The servers of ``--server`` (comma-separated, or a sequence), each checked: 1 to
    ``MAX_SERVERS`` distinct base URLs."""
    names = servers.split(",") if isinstance(servers, str) else list(servers)
    names = [name.strip() for name in names]
    if not names or "" in names:
        raise BridgeOptionsError("--server needs one or more URLs separated by commas")
    if len(names) > MAX_SERVERS:
        raise BridgeOptionsError(f"--server lists {len(names)} servers; at most {MAX_SERVERS}")
    urls = [bridge_url(name) for name in names]
    if len(set(urls)) != len(urls):
        raise BridgeOptionsError("--server lists the same server twice")
    return names


def failover_delay(failures: int, servers: int) -> float:
    """Seconds to wait after ``failures`` failed or lost connections in a row: none while
    some server of the round is untried, then 0.1 s after each full round, doubling to 5 s."""
    if failures % servers:
        return 0.0
    return min(0.1 * 2 ** (failures // servers - 1), 5.0)


def recording_trial(server: str | Sequence[str], token: str, timeout: float = 10.0) -> int:
    """The newest trial in status ``recording`` visible to the token (needs the read scope),
    from the first of the servers that answers."""
    failures = []
    for name in server_list(server):
        base = name.rstrip("/").replace("ws://", "http://", 1).replace("wss://", "https://", 1)
        request = urllib.request.Request(
            f"{base}/api/v1/trials?status=recording&page_size=500",
            headers={"Authorization": f"Bearer {token}"},
        )
        try:
            with urllib.request.urlopen(request, timeout=timeout) as response:
                items = json.load(response)["items"]
            break
        except (urllib.error.URLError, OSError, ValueError, KeyError) as exc:
            failures.append(f"{name}: {exc}")
    else:
        raise BridgeOptionsError(
            f"could not list recording trials ({'; '.join(failures)}); pass --trial"
        )
    if not items:
        raise BridgeOptionsError(
            "no trial is recording for this account; create one or pass --trial"
        )
    return max(item["id"] for item in items)


@dataclass
class Batch:
    """Consecutive samples sent and acknowledged as one unit; its samples never change once
    sealed (``sends`` counts transmissions)."""

    first_seq: int
    opened_at: float
    rows: list[list[Any]] = field(default_factory=list)
    gaps: list[dict[str, Any]] = field(default_factory=list)
    sends: int = 0


@dataclass
class BridgeStats:
    """What a bridge run did."""

    samples_read: int = 0
    batches_sealed: int = 0
    batches_sent: int = 0
    batches_acked: int = 0
    duplicates: int = 0
    resent: int = 0
    connects: int = 0
    overflow_samples: int = 0
    unacked_at_exit: int = 0
    acked_samples: int = 0
    failovers: int = 0


class BatchBuffer:
    """Sealed, unacknowledged batches (oldest first) plus the batch being filled; thread-safe.

    Parameters
    ----------
    batch_samples : int
        Samples per batch.
    max_delay_s : float
        Age of the open batch's first sample at which it is sealed (once ``max_waiting``
        allows).
    max_buffered_samples : int
        Bound on unacknowledged samples; beyond it the oldest batch is dropped (as a gap).
    max_waiting : int or None
        Sealing by age waits while this many sealed batches are unacknowledged (the client
        tries again on each acknowledgement); None: it never waits.
    """

    def __init__(
        self,
        batch_samples: int,
        max_delay_s: float,
        max_buffered_samples: int,
        max_waiting: int | None = None,
    ) -> None:
        if not 1 <= batch_samples <= MAX_BATCH_SAMPLES:
            raise BridgeOptionsError(f"batch_samples must be between 1 and {MAX_BATCH_SAMPLES}")
        if max_delay_s <= 0 or max_buffered_samples < batch_samples:
            raise BridgeOptionsError(
                "need max_delay_s > 0 and max_buffered_samples >= batch_samples"
            )
        self.batch_samples = batch_samples
        self.max_delay_s = max_delay_s
        self.max_buffered_samples = max_buffered_samples
        self.max_waiting = max_waiting
        self.stats = BridgeStats()
        self._lock = threading.Lock()
        self._sealed: deque[Batch] = deque()
        self._open: Batch | None = None
        self._pending_gaps: list[dict[str, Any]] = []
        self._buffered = 0

    def add(self, rows: list[list[Any]], gaps: list[dict[str, Any]], now: float) -> bool:
        """Append samples and gaps (in reading order); returns whether a batch was sealed."""
        sealed = False
        with self._lock:
            if gaps and self._open is not None:
                self._seal()  # the gap lies after the open batch's samples
                sealed = True
            self._pending_gaps.extend(gaps)
            for row in rows:
                if self._open is None:
                    self._open = Batch(row[0], now, gaps=self._pending_gaps)
                    self._pending_gaps = []
                self._open.rows.append(row)
                if len(self._open.rows) >= self.batch_samples:
                    self._seal()
                    sealed = True
            self.stats.samples_read += len(rows)
        return sealed

    def seal_due(self, now: float, force: bool = False) -> bool:
        """Seal the open batch if its first sample waited ``max_delay_s`` and fewer than
        ``max_waiting`` batches await their acknowledgement (or ``force``)."""
        with self._lock:
            if self._open is None:
                return False
            due = now - self._open.opened_at >= self.max_delay_s and not self._waiting()
            if not (force or due):
                return False
            self._seal()
            return True

    def due_in(self, now: float) -> float | None:
        """Seconds until the open batch is old enough to seal (None: no open batch, or it
        waits for an acknowledgement, which seals it)."""
        with self._lock:
            if self._open is None or self._waiting():
                return None
            return max(0.0, self._open.opened_at + self.max_delay_s - now)

    def _waiting(self) -> bool:
        """Whether sealing by age waits for an acknowledgement (call with the lock held)."""
        return self.max_waiting is not None and len(self._sealed) >= self.max_waiting

    def _seal(self) -> None:
        assert self._open is not None
        self._sealed.append(self._open)
        self._buffered += len(self._open.rows)
        self._open = None
        self.stats.batches_sealed += 1
        while self._buffered > self.max_buffered_samples and len(self._sealed) > 1:
            lost = self._sealed.popleft()
            self._buffered -= len(lost.rows)
            self.stats.overflow_samples += len(lost.rows)
            count = lost.rows[-1][0] - lost.first_seq + 1
            gap = {"first_missing": lost.first_seq, "count": count, "reason": "bridge_overflow"}
            self._pending_gaps.extend([*lost.gaps, gap])
            logger.warning(
                "bridge buffer full: dropped %d samples from seq %d", count, lost.first_seq
            )

    def unacked(self) -> list[Batch]:
        """Sealed batches not yet acknowledged, oldest first."""
        with self._lock:
            return list(self._sealed)

    def ack(self, first_seq: int, duplicate: bool) -> Batch | None:
        """Forget an acknowledged batch; returns it (None if it was not buffered)."""
        with self._lock:
            for batch in self._sealed:
                if batch.first_seq == first_seq:
                    self._sealed.remove(batch)
                    self._buffered -= len(batch.rows)
                    self.stats.batches_acked += 1
                    self.stats.acked_samples += len(batch.rows)
                    self.stats.duplicates += duplicate
                    return batch
        return None

    def empty(self) -> bool:
        with self._lock:
            return not self._sealed and self._open is None


class BridgeClient:
    """Stream a serial port to a server's ``/api/v1/ingest/bridge`` (see the module docstring).

    Parameters
    ----------
    port : str
        Serial device or pyserial URL of the scalpel.
    server : str or sequence of str
        Base URL of the server, e.g. ``http://127.0.0.1:8000``, or several (comma-separated):
        the bridge fails over between them in order (see the module docstring).
    token : str
        API token with the ``ingest`` scope.
    trial_id : int
        The recording trial to stream into.
    protocol : Protocol or None
        Wire format; ``None`` detects it.
    stream_id : str, optional
        Continue an earlier stream; a new one by default.
    batch_samples, max_delay_s, max_buffered_samples
        Batching and the bound of the unacknowledged buffer (see :class:`BatchBuffer`; a
        batch is sealed by age only once the one before it is acknowledged).
    window : int
        Batches sent ahead of their acknowledgement (full batches, and those left
        unacknowledged by a lost connection).
    nominal_rate_hz : float
        Sample rate the reader assumes to estimate gaps in the text protocol.
    reader_factory : callable
        Builds the reader (``ScalpelReader``).
    on_ack : callable, optional
        Called with each acknowledged batch (on the sending thread).
    """

    def __init__(
        self,
        *,
        port: str,
        server: str | Sequence[str],
        token: str,
        trial_id: int,
        protocol: Protocol | None = None,
        stream_id: str | None = None,
        batch_samples: int = 250,
        max_delay_s: float = 0.01,
        max_buffered_samples: int = 2_000_000,
        window: int = 16,
        nominal_rate_hz: float = 30.0,
        reader_factory: ReaderFactory = ScalpelReader,
        on_ack: Callable[[Batch], None] | None = None,
    ) -> None:
        if not token:
            raise BridgeOptionsError("--token is required: create one with the 'ingest' scope")
        if window < 1:
            raise BridgeOptionsError("window must be at least 1")
        self.urls = [bridge_url(name) for name in server_list(server)]
        self._server = 0
        self.token = token
        self.trial_id = trial_id
        self.stream_id = stream_id or f"bridge-{uuid4().hex[:16]}"
        self.window = window
        self.on_ack = on_ack
        self.buffer = BatchBuffer(batch_samples, max_delay_s, max_buffered_samples, max_waiting=1)
        self._reader = reader_factory(port, protocol=protocol, nominal_rate_hz=nominal_rate_hz)
        self._stop = threading.Event()
        self._reading_done = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake: asyncio.Event | None = None

    @property
    def stats(self) -> BridgeStats:
        return self.buffer.stats

    @property
    def url(self) -> str:
        """The bridge URL of the server streamed to now (or tried next)."""
        return self.urls[self._server]

    def _next_server(self, failures: int) -> float:
        """Move on to the next server; returns the back-off to sleep first."""
        if len(self.urls) > 1:
            self._server = (self._server + 1) % len(self.urls)
            self.stats.failovers += 1
            logger.info("switching to %s", self.url)
        return failover_delay(failures, len(self.urls))

    def stop(self) -> None:
        """Stop reading; :meth:`run` then sends what is left and returns."""
        self._stop.set()

    def run(self, duration: float | None = None, drain_timeout: float = 10.0) -> BridgeStats:
        """Stream until :meth:`stop`, ``duration`` seconds or Ctrl-C; then drain the buffer.

        Raises
        ------
        BridgeError
            The server refused the token, the trial or a batch.
        """
        self._reader.open()
        reader = threading.Thread(target=self._read, args=(duration,), daemon=True)
        reader.start()
        try:
            asyncio.run(self._send(drain_timeout))
        except KeyboardInterrupt:
            logger.info("interrupted; %d batches unacknowledged", len(self.buffer.unacked()))
        finally:
            self._stop.set()
            reader.join(5.0)
        self.stats.unacked_at_exit = len(self.buffer.unacked())
        return self.stats

    # -- reading (thread) ----------------------------------------------------------------

    def _read(self, duration: float | None) -> None:
        deadline = None if duration is None else time.monotonic() + duration
        try:
            while not self._stop.is_set() and (deadline is None or time.monotonic() < deadline):
                rows, gaps = [], []
                due = self.buffer.due_in(time.monotonic())  # never sleep past a batch's age
                for event in self._reader.poll(0.02 if due is None else min(0.02, due + 1e-4)):
                    if isinstance(event, Sample):
                        errors = int(event.active_errors) | int(event.reference_errors) << 4
                        rows.append(
                            [event.seq, event.device_time_us, event.active, event.reference, errors]
                        )
                    elif isinstance(event, Gap):
                        gaps.append(
                            {
                                "first_missing": event.first_missing,
                                "count": event.count,
                                "reason": event.reason.value,
                                "estimated": event.estimated,
                            }
                        )
                now = time.monotonic()
                sealed = self.buffer.add(rows, gaps, now)
                if self.buffer.seal_due(now) or sealed:
                    self._notify()
        finally:
            self._reader.close()
            self.buffer.seal_due(time.monotonic(), force=True)
            self._reading_done.set()
            self._notify()

    def _notify(self) -> None:
        loop, wake = self._loop, self._wake
        if loop is not None and wake is not None:
            with contextlib.suppress(RuntimeError):  # the sender has finished
                loop.call_soon_threadsafe(wake.set)

    # -- sending (event loop) ------------------------------------------------------------

    def _finished(self) -> bool:
        return self._reading_done.is_set() and self.buffer.empty()

    async def _send(self, drain_timeout: float) -> None:
        self._loop = asyncio.get_running_loop()
        self._wake = asyncio.Event()
        failures = 0  # connection attempts failed or lost in a row, over every server
        drain_deadline: float | None = None
        while not self._finished():
            if self._reading_done.is_set():
                drain_deadline = drain_deadline or time.monotonic() + drain_timeout
                if time.monotonic() > drain_deadline:
                    logger.warning(
                        "giving up with %d batches unacknowledged", len(self.buffer.unacked())
                    )
                    return
            try:
                async with connect(
                    self.url,
                    additional_headers={"Authorization": f"Bearer {self.token}"},
                    open_timeout=5,
                    max_size=MAX_MESSAGE_BYTES,
                ) as socket:
                    self.stats.connects += 1
                    failures = 0
                    await self._exchange(socket, drain_deadline)
            except BridgeError:
                raise
            except ConnectionClosed as exc:
                _raise_if_refused(exc)
                failures += 1
                logger.info("connection to %s lost (%s)", self.url, exc)
                await asyncio.sleep(self._next_server(failures))
            except (OSError, InvalidHandshake, TimeoutError) as exc:
                failures += 1
                logger.info("%s unreachable (%s)", self.url, exc)
                await asyncio.sleep(self._next_server(failures))
            except InvalidURI as exc:
                raise BridgeOptionsError(str(exc)) from exc

    async def _exchange(self, socket: ClientConnection, drain_deadline: float | None) -> None:
        """One connection: send unacknowledged batches (all again), take acks, until done."""
        in_flight: dict[int, Batch] = {}
        receiver = asyncio.create_task(self._receive(socket, in_flight))
        first = True
        try:
            while not self._finished():
                if receiver.done():
                    receiver.result()  # the server's refusal, or its closing frame
                    raise ConnectionResetError("the server closed the connection")
                if drain_deadline is not None and time.monotonic() > drain_deadline:
                    return
                assert self._wake is not None
                self._wake.clear()
                for batch in self.buffer.unacked():
                    if len(in_flight) >= self.window:
                        break
                    if batch.first_seq in in_flight:
                        continue
                    await socket.send(self._message(batch, first))
                    first = False
                    in_flight[batch.first_seq] = batch
                    batch.sends += 1
                    self.stats.batches_sent += 1
                    self.stats.resent += batch.sends > 1
                with_timeout = asyncio.wait_for(self._wake.wait(), timeout=0.1)
                with contextlib.suppress(TimeoutError):
                    await with_timeout
        finally:
            receiver.cancel()
            with contextlib.suppress(asyncio.CancelledError, ConnectionClosed):
                await receiver

    async def _receive(self, socket: ClientConnection, in_flight: dict[int, Batch]) -> None:
        async for raw in socket:
            reply = json.loads(raw)
            if reply.get("type") == "error":
                raise BridgeError(f"server refused: {reply.get('code')}: {reply.get('message')}")
            if reply.get("type") == "ack" and reply.get("stream_id") == self.stream_id:
                first_seq = int(reply["first_seq"])
                in_flight.pop(first_seq, None)
                batch = self.buffer.ack(first_seq, bool(reply.get("duplicate")))
                if batch is not None and self.on_ack is not None:
                    self.on_ack(batch)
                self.buffer.seal_due(time.monotonic())  # what gathered while it was stored
                assert self._wake is not None
                self._wake.set()

    def _message(self, batch: Batch, with_device: bool) -> bytes:
        """The batch as a binary message (its samples as one block, see
        :func:`~forceskill.services.ingest.bridge.binary_batch`)."""
        stats = self._reader.stats
        header: dict[str, Any] = {
            "type": "batch",
            "stream_id": self.stream_id,
            "trial_id": self.trial_id,
            "first_seq": batch.first_seq,
            "gaps": batch.gaps,
            "counters": {
                "crc_errors": stats.crc_errors,
                "malformed": stats.malformed,
                "garbage_bytes": stats.garbage_bytes,
                "reconnects": stats.reconnects,
            },
        }
        if with_device:
            info = self._reader.info
            header["device"] = {
                "port": self._reader.port,
                "protocol": stats.protocol.value if stats.protocol else None,
                "serial_number": info.serial_number if info else None,
                "firmware_version": info.firmware_version if info else None,
            }
        return binary_batch(header, block_from_rows(batch.rows))
