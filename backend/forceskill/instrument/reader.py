"""Serial reader for the scalpel: pyserial port in, typed samples, gaps and replies out.

The reader auto-detects the protocol, gives every sample a host sequence number that is
continuous over the whole session (device sequence numbers in the framed protocol, assigned
by the host in the text protocol), records every loss as a :class:`Gap`, and reopens the
port with exponential backoff after it disappears (a USB unplug, or the emulator closing its
pseudo-terminal). It is synchronous: call :meth:`ScalpelReader.poll` in a loop or thread.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from enum import StrEnum
from typing import Literal

import serial

from forceskill.instrument.protocol import (
    Ack,
    ChannelError,
    DeviceInfo,
    Protocol,
    SampleRecord,
    StreamParser,
    encode_info_request,
    encode_set_rate,
    encode_start,
    encode_stop,
    encode_tare,
)

__all__ = [
    "ConnectionEvent",
    "Gap",
    "GapReason",
    "ReaderEvent",
    "ReaderStats",
    "Sample",
    "ScalpelConnectionError",
    "ScalpelReader",
]

logger = logging.getLogger(__name__)

_SEQ_MODULUS = 1 << 32
_READ_CHUNK = 4096
_UNMATCHED_TAIL = 512


class ScalpelConnectionError(ConnectionError):
    """The port could not be opened, or the device did not answer in time."""


class GapReason(StrEnum):
    """Why samples are missing."""

    DROPPED = "dropped"  # sequence jump on a live link (device buffer full, corrupted frame)
    DISCONNECT = "disconnect"  # the port went away and came back
    DEVICE_RESTART = "device_restart"  # device sequence numbers restarted (power cycle)


@dataclass(frozen=True, slots=True)
class Sample:
    """One reading of both coils.

    ``seq`` is the host sequence number (continuous over reconnects; missing numbers are
    reported as gaps). ``differential = active - reference`` in raw counts (the input to
    calibration); ``compensated`` is the firmware's tared, drift-tracked differential, framed
    protocol only. ``host_time`` is :func:`time.monotonic` at receipt.
    """

    seq: int
    device_seq: int | None
    device_time_us: int | None
    host_time: float
    active: int
    reference: int
    differential: int
    compensated: int | None
    active_errors: ChannelError
    reference_errors: ChannelError

    @property
    def ok(self) -> bool:
        """Whether neither channel reported an LDC1612 error."""
        return not (self.active_errors or self.reference_errors)


@dataclass(frozen=True, slots=True)
class Gap:
    """Host sequence numbers ``first_missing`` .. ``first_missing + count - 1`` are lost.

    ``estimated`` is true when the count comes from elapsed time times the sample rate (text
    protocol or device restart) rather than from device sequence numbers.
    """

    first_missing: int
    count: int
    reason: GapReason
    estimated: bool = False

    @property
    def last_missing(self) -> int:
        """The last lost host sequence number."""
        return self.first_missing + self.count - 1


@dataclass(frozen=True, slots=True)
class ConnectionEvent:
    """The port went away or was reopened."""

    kind: Literal["disconnected", "reconnected"]
    host_time: float
    detail: str


ReaderEvent = Sample | Gap | DeviceInfo | Ack | ConnectionEvent


@dataclass(slots=True)
class ReaderStats:
    """Counters over the reader's lifetime."""

    protocol: Protocol | None = None
    bytes_read: int = 0
    samples: int = 0
    dropped_samples: int = 0
    gaps: int = 0
    crc_errors: int = 0
    malformed: int = 0
    garbage_bytes: int = 0
    disconnects: int = 0
    reconnects: int = 0


SerialFactory = Callable[..., serial.SerialBase]


class ScalpelReader:
    """Read a scalpel (or the emulator) on a serial port.

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyACM0``, a pty path); opened with ``serial.Serial``.
    protocol : Protocol or None
        Wire format; ``None`` detects it from the first valid record.
    baudrate : int
        Nominal baud rate (the original scalpel's 9600; USB CDC ignores it).
    nominal_rate_hz : float
        Sample rate assumed to estimate gaps when the device cannot tell (text protocol,
        device restart) and no info reply said otherwise.
    start_streaming : bool
        Send the start byte on open and after every reconnect.
    reconnect : bool
        Reopen the port after it disappears; otherwise a disconnect ends :meth:`events`.
    backoff_initial, backoff_max : float
        First and longest wait between reopen attempts, seconds (doubling in between).
    serial_factory : callable
        Opens the port; ``serial.Serial`` (a device path, never a pyserial URL such as
        ``socket://``) by default; tests may substitute.
    """

    def __init__(
        self,
        port: str,
        *,
        protocol: Protocol | None = None,
        baudrate: int = 9600,
        nominal_rate_hz: float = 30.0,
        start_streaming: bool = True,
        reconnect: bool = True,
        backoff_initial: float = 0.05,
        backoff_max: float = 2.0,
        serial_factory: SerialFactory | None = None,
    ) -> None:
        if not port:
            raise ValueError("port must name a serial device, e.g. /dev/ttyACM0")
        if not nominal_rate_hz > 0:
            raise ValueError(f"nominal_rate_hz must be positive, got {nominal_rate_hz}")
        if not 0 < backoff_initial <= backoff_max:
            raise ValueError("need 0 < backoff_initial <= backoff_max")
        self.port = port
        self.baudrate = baudrate
        self.nominal_rate_hz = float(nominal_rate_hz)
        self.start_streaming = start_streaming
        self.reconnect = reconnect
        self.backoff_initial = backoff_initial
        self.backoff_max = backoff_max
        self._serial_factory = serial_factory
        self._requested_protocol = protocol
        self._parser = StreamParser(protocol)
        self._serial: serial.SerialBase | None = None
        self._pending: deque[ReaderEvent] = deque()
        self._stats = ReaderStats(protocol=protocol)
        self._info: DeviceInfo | None = None
        self._next_host_seq = 0
        self._expected_device_seq: int | None = None
        self._last_sample_time: float | None = None
        self._disconnected_since: float | None = None
        self._next_attempt = 0.0
        self._backoff = backoff_initial
        self._closed = True
        self._unmatched = bytearray()

    # -- lifecycle -------------------------------------------------------------------------

    def open(self) -> None:
        """Open the port and, if configured, start streaming.

        Raises
        ------
        ScalpelConnectionError
            If the port cannot be opened.
        """
        try:
            self._serial = self._open_port()
        except (serial.SerialException, OSError, ValueError) as error:
            raise ScalpelConnectionError(f"cannot open {self.port}: {error}") from error
        self._closed = False
        if self.start_streaming:
            self.send(encode_start())

    def close(self) -> None:
        """Close the port (no stop command is sent, so a device keeps its state)."""
        self._closed = True
        if self._serial is not None:
            try:
                self._serial.close()
            except (serial.SerialException, OSError):
                logger.debug("error while closing %s", self.port, exc_info=True)
            self._serial = None

    def __enter__(self) -> ScalpelReader:
        self.open()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        """Whether the port is open right now."""
        return self._serial is not None

    @property
    def info(self) -> DeviceInfo | None:
        """The last info reply received, if any."""
        return self._info

    @property
    def bytes_since_sample(self) -> bytes:
        """The last bytes read since the last valid sample (at most 512): what came instead."""
        return bytes(self._unmatched)

    @property
    def requested_protocol(self) -> Protocol | None:
        """The protocol forced when the reader was made (``None``: detected)."""
        return self._requested_protocol

    @property
    def protocol(self) -> Protocol | None:
        """The detected (or configured) protocol."""
        return self._parser.protocol or self._requested_protocol

    @property
    def stats(self) -> ReaderStats:
        """A snapshot of the counters."""
        parser = self._parser.stats
        return ReaderStats(
            protocol=self.protocol,
            bytes_read=self._stats.bytes_read,
            samples=self._stats.samples,
            dropped_samples=self._stats.dropped_samples,
            gaps=self._stats.gaps,
            crc_errors=parser.crc_errors,
            malformed=parser.malformed,
            garbage_bytes=parser.garbage_bytes,
            disconnects=self._stats.disconnects,
            reconnects=self._stats.reconnects,
        )

    # -- commands --------------------------------------------------------------------------

    def send(self, command: bytes) -> bool:
        """Write a command; returns ``False`` (and handles the disconnect) if the port is gone."""
        if self._serial is None:
            return False
        try:
            self._serial.write(command)
            self._serial.flush()
        except (serial.SerialException, OSError) as error:
            self._lost(f"write failed: {error}")
            return False
        return True

    def start(self) -> bool:
        """Start streaming (byte ``2``)."""
        self.start_streaming = True
        return self.send(encode_start())

    def stop(self) -> bool:
        """Stop streaming; no start byte is sent on later reconnects."""
        self.start_streaming = False
        return self.send(encode_stop())

    def tare(self) -> bool:
        """Ask the firmware to re-tare its baseline."""
        return self.send(encode_tare())

    def set_rate(self, rate_hz: int) -> bool:
        """Ask the device to sample at ``rate_hz`` (its Ack reports the outcome)."""
        sent = self.send(encode_set_rate(rate_hz))
        if sent:
            self.nominal_rate_hz = float(rate_hz)
        return sent

    def request_info(self, timeout: float = 2.0) -> DeviceInfo:
        """Ask for firmware version, serial number and rate, and wait for the reply.

        Other events that arrive meanwhile are kept for the next :meth:`poll`.

        Raises
        ------
        ScalpelConnectionError
            If no info reply arrives within ``timeout`` seconds.
        """
        deadline = time.monotonic() + timeout
        held: list[ReaderEvent] = []
        self.send(encode_info_request())
        try:
            while (remaining := deadline - time.monotonic()) > 0:
                events = self.poll(min(remaining, 0.1))
                for position, event in enumerate(events):
                    if isinstance(event, DeviceInfo):
                        held.extend(events[position + 1 :])  # keep what came after the reply
                        return event
                    held.append(event)
        finally:
            self._pending.extendleft(reversed(held))
        raise ScalpelConnectionError(f"no info reply from {self.port} within {timeout} s")

    # -- reading ---------------------------------------------------------------------------

    def poll(self, timeout: float = 0.1) -> list[ReaderEvent]:
        """Wait up to ``timeout`` seconds for data and return the events it produced.

        Handles disconnects (a :class:`ConnectionEvent`) and reopening with backoff; never
        raises for device or link faults.
        """
        if self._pending:
            events = list(self._pending)
            self._pending.clear()
            return events
        if self._closed:
            return []
        if self._serial is None:
            return self._try_reconnect(timeout)
        try:
            if self._serial.timeout != timeout:  # pyserial reconfigures the port on every set
                self._serial.timeout = timeout
            data = self._serial.read(1)
            if data:
                waiting = self._serial.in_waiting
                if waiting:
                    data += self._serial.read(min(waiting, _READ_CHUNK))
        except (serial.SerialException, OSError) as error:
            self._lost(f"read failed: {error}")
            events = list(self._pending)
            self._pending.clear()
            return events
        return self._handle_bytes(data, time.monotonic())

    def events(self, duration: float | None = None) -> Iterator[ReaderEvent]:
        """Yield events for ``duration`` seconds (forever if ``None``) or until closed."""
        deadline = None if duration is None else time.monotonic() + duration
        while not self._closed:
            if not self.reconnect and self._serial is None:
                return
            remaining = 0.1 if deadline is None else deadline - time.monotonic()
            if remaining <= 0:
                return
            yield from self.poll(min(remaining, 0.1))

    # -- internals -------------------------------------------------------------------------

    def _open_port(self) -> serial.SerialBase:
        factory = self._serial_factory or serial.Serial
        return factory(self.port, baudrate=self.baudrate, timeout=0.1)

    def _lost(self, detail: str) -> None:
        logger.warning("scalpel on %s disconnected: %s", self.port, detail)
        if self._serial is not None:
            try:
                self._serial.close()
            except (serial.SerialException, OSError):
                logger.debug("error closing a lost port", exc_info=True)
        self._serial = None
        self._stats.disconnects += 1
        now = time.monotonic()
        self._disconnected_since = now
        self._backoff = self.backoff_initial
        self._next_attempt = now + self._backoff
        self._pending.append(ConnectionEvent("disconnected", now, detail))

    def _try_reconnect(self, timeout: float) -> list[ReaderEvent]:
        if not self.reconnect:
            return []
        wait = self._next_attempt - time.monotonic()
        if wait > 0:
            time.sleep(min(wait, timeout))
            if wait > timeout:
                return []
        try:
            self._serial = self._open_port()
        except (serial.SerialException, OSError, ValueError) as error:
            self._backoff = min(self._backoff * 2, self.backoff_max)
            self._next_attempt = time.monotonic() + self._backoff
            logger.debug(
                "reopen of %s failed (%s); next try in %.2f s", self.port, error, self._backoff
            )
            return []
        self._stats.reconnects += 1
        self._parser.discard_partial()
        logger.info("scalpel on %s reconnected", self.port)
        event = ConnectionEvent("reconnected", time.monotonic(), f"reopened {self.port}")
        if self.start_streaming:
            self.send(encode_start())
        return [event]

    def _handle_bytes(self, data: bytes, now: float) -> list[ReaderEvent]:
        self._stats.bytes_read += len(data)
        events: list[ReaderEvent] = []
        self._unmatched += data
        for record in self._parser.feed(data):
            if isinstance(record, SampleRecord):
                self._unmatched.clear()
                events.extend(self._sequence(record, now))
            else:
                if isinstance(record, DeviceInfo):
                    self._info = record
                    self.nominal_rate_hz = float(record.rate_hz) or self.nominal_rate_hz
                events.append(record)
        del self._unmatched[:-_UNMATCHED_TAIL]
        return events

    def _estimated_missing(self, now: float) -> int:
        if self._last_sample_time is None:
            return 0
        return max(0, round((now - self._last_sample_time) * self.nominal_rate_hz) - 1)

    def _sequence(self, record: SampleRecord, now: float) -> list[ReaderEvent]:
        events: list[ReaderEvent] = []
        after_disconnect = self._disconnected_since is not None
        if record.device_seq is None:
            missing = self._estimated_missing(now) if after_disconnect else 0
            if missing:
                events.append(self._gap(self._next_host_seq, missing, GapReason.DISCONNECT, True))
        elif self._expected_device_seq is not None:
            jump = (record.device_seq - self._expected_device_seq) % _SEQ_MODULUS
            if 0 < jump < _SEQ_MODULUS // 2:
                reason = GapReason.DISCONNECT if after_disconnect else GapReason.DROPPED
                events.append(self._gap(self._next_host_seq, jump, reason, False))
            elif jump != 0:
                missing = self._estimated_missing(now)
                if missing:
                    events.append(
                        self._gap(self._next_host_seq, missing, GapReason.DEVICE_RESTART, True)
                    )
        if record.device_seq is not None:
            self._expected_device_seq = (record.device_seq + 1) % _SEQ_MODULUS
        seq = self._next_host_seq
        self._next_host_seq += 1
        self._last_sample_time = now
        self._disconnected_since = None
        self._stats.samples += 1
        events.append(
            Sample(
                seq=seq,
                device_seq=record.device_seq,
                device_time_us=record.device_time_us,
                host_time=now,
                active=record.active,
                reference=record.reference,
                differential=record.active - record.reference,
                compensated=record.compensated,
                active_errors=record.active_errors,
                reference_errors=record.reference_errors,
            )
        )
        return events

    def _gap(self, first: int, count: int, reason: GapReason, estimated: bool) -> Gap:
        self._next_host_seq = first + count
        self._stats.dropped_samples += count
        self._stats.gaps += 1
        logger.info("gap of %d samples from seq %d (%s)", count, first, reason.value)
        return Gap(first, count, reason, estimated)
