"""Scalpel wire protocols: incremental, never-raising parsers and command encoders.

The scalpel of thesis section 5.2 streams two LDC1612 channels (active and reference coil);
force is proportional to their drift-compensated difference (about 3,752 counts per newton).

Two device -> host formats are understood (``firmware/PROTOCOL.md`` is the specification):

* **framed** -- ``COBS(type | payload | CRC-16/CCITT-FALSE big-endian) 0x00``; little-endian
  payload fields; sample frames carry a sequence number and the device time in microseconds.
* **text** -- the original scalpel's format: one line per sample, two whitespace-separated
  tokens, each a one-character tag followed by the channel's reading in hexadecimal (active
  coil first, reference coil second).

Commands (host -> device) are single ASCII bytes in both protocols; ``b"2"`` starts streaming.
The parsers take arbitrary byte chunks, resynchronise after garbage, count what they discard
and never raise.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from enum import IntFlag, StrEnum

__all__ = [
    "FRAME_TYPE_ACK",
    "FRAME_TYPE_INFO",
    "FRAME_TYPE_SAMPLE",
    "MAX_RATE_HZ",
    "MIN_RATE_HZ",
    "Ack",
    "ChannelError",
    "DeviceInfo",
    "FramedDecoder",
    "InvalidCommandError",
    "ParsedRecord",
    "ParserStats",
    "Protocol",
    "SampleRecord",
    "StreamParser",
    "TextDecoder",
    "cobs_decode",
    "cobs_encode",
    "crc16_ccitt_false",
    "encode_ack_frame",
    "encode_info_frame",
    "encode_info_request",
    "encode_sample_frame",
    "encode_sample_line",
    "encode_set_rate",
    "encode_start",
    "encode_stop",
    "encode_tare",
]

FRAME_TYPE_SAMPLE = 0x01
FRAME_TYPE_INFO = 0x02
FRAME_TYPE_ACK = 0x03
MIN_RATE_HZ = 1
MAX_RATE_HZ = 2000
DATA_MASK = 0x0FFFFFFF

_SAMPLE_STRUCT = struct.Struct("<IQIIi")
_INFO_STRUCT = struct.Struct("<BBBBHB")
_SERIAL_MAX = 24
# longest body: type + info payload + serial + CRC; COBS adds one byte per 254
_FRAME_BODY_MAX = 1 + _INFO_STRUCT.size + _SERIAL_MAX + 2
_FRAME_WIRE_MAX = _FRAME_BODY_MAX + 1
_FRAME_WIRE_MIN = 4  # code byte + type + CRC (empty payload)
_SEGMENT_LIMIT = 4096  # bytes kept while waiting for a delimiter
_TEXT_LINE_MAX = 128
_TEXT_SAMPLE = re.compile(rb"[ \t]*(\S)([0-9A-Fa-f]{1,8})[ \t]+(\S)([0-9A-Fa-f]{1,8})[ \t]*")
_TEXT_INFO = re.compile(rb"#info((?: [a-z]+=[\x21-\x7e]*)*)[ \t]*")
_TEXT_ACK = re.compile(rb"#(ok|err) ([\x21-\x7e])(?: ([0-9]{1,3}))?[ \t]*")


class Protocol(StrEnum):
    """Device -> host wire format."""

    FRAMED = "framed"
    TEXT = "text"


class ChannelError(IntFlag):
    """LDC1612 error bits of one channel (DATAx_MSB bits 15..12, on the wire bits 31..28)."""

    NONE = 0
    AMPLITUDE = 0x1
    WATCHDOG = 0x2
    OVER_RANGE = 0x4
    UNDER_RANGE = 0x8


class InvalidCommandError(ValueError):
    """A command cannot be encoded (e.g. a sample rate outside the supported range)."""


@dataclass(frozen=True, slots=True)
class SampleRecord:
    """One sample as it came off the wire, before host-side sequencing.

    ``active`` and ``reference`` are the 28-bit LDC1612 conversion results (counts);
    ``compensated`` is the firmware's tared, drift-tracked active - reference (framed only).
    ``device_seq`` and ``device_time_us`` are ``None`` in the text protocol.
    """

    device_seq: int | None
    device_time_us: int | None
    active: int
    reference: int
    active_errors: ChannelError
    reference_errors: ChannelError
    compensated: int | None


@dataclass(frozen=True, slots=True)
class DeviceInfo:
    """Reply to the info command: firmware version, serial number, current rate."""

    protocol_version: int
    firmware_version: str
    serial_number: str
    rate_hz: int
    protocol: Protocol


@dataclass(frozen=True, slots=True)
class Ack:
    """Reply to a command; ``status`` is the firmware's ``fs_status_t`` (0 = OK)."""

    command: str
    status: int

    @property
    def ok(self) -> bool:
        """Whether the device accepted the command."""
        return self.status == 0


ParsedRecord = SampleRecord | DeviceInfo | Ack


@dataclass(slots=True)
class ParserStats:
    """What a parser has seen: good records and what it had to discard."""

    bytes_in: int = 0
    records: int = 0
    crc_errors: int = 0
    malformed: int = 0
    garbage_bytes: int = 0


def _crc16_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table.append(crc)
    return tuple(table)


_CRC16_TABLE = _crc16_table()


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0); check 0x29B1."""
    crc = 0xFFFF
    table = _CRC16_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (no delimiter appended); the result contains no 0x00."""
    out = bytearray([0])
    code_at, code = 0, 1
    for byte in data:
        if byte == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
            continue
        out.append(byte)
        code += 1
        if code == 0xFF:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Decode one COBS block (delimiter excluded); ``None`` if it is not valid COBS."""
    if 0 in data:
        return None
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if end > n:
            return None
        out += data[i + 1 : end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def _frame(body: bytes) -> bytes:
    crc = crc16_ccitt_false(body)
    return cobs_encode(body + bytes([crc >> 8, crc & 0xFF])) + b"\x00"


def _channel_word(value: int, errors: ChannelError) -> int:
    return (int(errors) & 0xF) << 28 | (value & DATA_MASK)


def encode_sample_frame(record: SampleRecord) -> bytes:
    """The wire bytes of a sample frame (what the firmware sends); used by tests and tools."""
    payload = _SAMPLE_STRUCT.pack(
        record.device_seq or 0,
        record.device_time_us or 0,
        _channel_word(record.active, record.active_errors),
        _channel_word(record.reference, record.reference_errors),
        record.compensated or 0,
    )
    return _frame(bytes([FRAME_TYPE_SAMPLE]) + payload)


def encode_info_frame(info: DeviceInfo) -> bytes:
    """The wire bytes of an info frame."""
    major, minor, patch = (int(part) for part in info.firmware_version.split("."))
    head = _INFO_STRUCT.pack(
        info.protocol_version, major, minor, patch, info.rate_hz, info.protocol is Protocol.TEXT
    )
    return _frame(bytes([FRAME_TYPE_INFO]) + head + info.serial_number.encode("ascii"))


def encode_ack_frame(ack: Ack) -> bytes:
    """The wire bytes of an acknowledgement frame."""
    return _frame(bytes([FRAME_TYPE_ACK, ord(ack.command), ack.status]))


def encode_sample_line(record: SampleRecord) -> bytes:
    """The original text protocol's line for a sample: ``b"A0131C3A2 R0131B0F0\\r\\n"``."""
    return b"A%07X R%07X\r\n" % (record.active & DATA_MASK, record.reference & DATA_MASK)


def encode_start() -> bytes:
    """Start streaming (the original scalpel's start byte)."""
    return b"2"


def encode_stop() -> bytes:
    """Stop streaming."""
    return b"s"


def encode_tare() -> bytes:
    """Re-tare the firmware's baseline over the next samples."""
    return b"t"


def encode_info_request() -> bytes:
    """Ask for firmware version, serial number and rate."""
    return b"i"


def encode_set_rate(rate_hz: int) -> bytes:
    """Set the sample rate in Hz (integer, ``MIN_RATE_HZ`` .. ``MAX_RATE_HZ``)."""
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, int):
        raise InvalidCommandError(f"sample rate must be an integer number of Hz, got {rate_hz!r}")
    if not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:
        raise InvalidCommandError(
            f"sample rate {rate_hz} Hz is outside the supported {MIN_RATE_HZ}-{MAX_RATE_HZ} Hz"
        )
    return b"r%d\n" % rate_hz


_CHANNEL_ERRORS = tuple(ChannelError(flags) for flags in range(16))  # IntFlag() is slow


def _split_word(word: int) -> tuple[int, ChannelError]:
    return word & DATA_MASK, _CHANNEL_ERRORS[(word >> 28) & 0xF]


def _decode_payload(frame_type: int, payload: bytes) -> ParsedRecord | None:
    if frame_type == FRAME_TYPE_SAMPLE and len(payload) == _SAMPLE_STRUCT.size:
        seq, time_us, active_word, reference_word, compensated = _SAMPLE_STRUCT.unpack(payload)
        active, active_errors = _split_word(active_word)
        reference, reference_errors = _split_word(reference_word)
        return SampleRecord(
            seq, time_us, active, reference, active_errors, reference_errors, compensated
        )
    if frame_type == FRAME_TYPE_INFO and _INFO_STRUCT.size <= len(payload) <= _INFO_STRUCT.size + (
        _SERIAL_MAX
    ):
        version, major, minor, patch, rate, text_mode = _INFO_STRUCT.unpack_from(payload)
        serial = payload[_INFO_STRUCT.size :].decode("ascii", errors="replace")
        protocol = Protocol.TEXT if text_mode else Protocol.FRAMED
        return DeviceInfo(version, f"{major}.{minor}.{patch}", serial, rate, protocol)
    if frame_type == FRAME_TYPE_ACK and len(payload) == 2:
        return Ack(chr(payload[0]), payload[1])
    return None


class FramedDecoder:
    """Incremental decoder of the framed protocol.

    Bytes are collected up to each 0x00 delimiter. A segment that is not a valid frame is
    searched for a valid frame at its end (garbage that arrived just before a frame is then
    dropped, the frame kept); whatever is not part of a frame counts as garbage.
    """

    def __init__(self) -> None:
        self.stats = ParserStats()
        self._segment = bytearray()

    def discard_partial(self) -> None:
        """Forget a partly received frame (e.g. after a reconnect), counted as garbage."""
        self.stats.garbage_bytes += len(self._segment)
        self._segment.clear()

    def feed(self, data: bytes) -> list[ParsedRecord]:
        """Decode what ``data`` completes; keeps the incomplete tail for the next call."""
        self.stats.bytes_in += len(data)
        records: list[ParsedRecord] = []
        start = 0
        while True:
            end = data.find(b"\x00", start)
            if end < 0:
                self._segment += data[start:]
                if len(self._segment) > _SEGMENT_LIMIT:
                    excess = len(self._segment) - _FRAME_WIRE_MAX
                    self.stats.garbage_bytes += excess
                    del self._segment[:excess]
                return records
            self._segment += data[start:end]
            record = self._close_segment(bytes(self._segment))
            if record is not None:
                records.append(record)
            self._segment.clear()
            start = end + 1

    def _close_segment(self, segment: bytes) -> ParsedRecord | None:
        if not segment:
            return None
        record, crc_failed = self._decode(segment)
        if record is not None:
            self.stats.records += 1
            return record
        longest = min(len(segment) - 1, _FRAME_WIRE_MAX)
        for length in range(longest, _FRAME_WIRE_MIN - 1, -1):
            suffix_record, _ = self._decode(segment[-length:])
            if suffix_record is not None:
                self.stats.records += 1
                self.stats.garbage_bytes += len(segment) - length
                return suffix_record
        if crc_failed and len(segment) <= _FRAME_WIRE_MAX:
            self.stats.crc_errors += 1
        else:
            self.stats.malformed += 1
        self.stats.garbage_bytes += len(segment) + 1
        return None

    @staticmethod
    def _decode(wire: bytes) -> tuple[ParsedRecord | None, bool]:
        """(record, crc_failed) for one candidate frame."""
        if not _FRAME_WIRE_MIN <= len(wire) <= _FRAME_WIRE_MAX:
            return None, False
        body = cobs_decode(wire)
        if body is None or len(body) < 3:
            return None, False
        crc = crc16_ccitt_false(body[:-2])
        if body[-2] != crc >> 8 or body[-1] != crc & 0xFF:
            return None, True
        return _decode_payload(body[0], body[1:-2]), False


class TextDecoder:
    """Incremental decoder of the original text protocol (plus our ``#`` reply lines)."""

    def __init__(self) -> None:
        self.stats = ParserStats()
        self._line = bytearray()
        self._overlong = False

    def discard_partial(self) -> None:
        """Forget a partly received line, counted as garbage."""
        self.stats.garbage_bytes += len(self._line)
        self._line.clear()
        self._overlong = False

    def feed(self, data: bytes) -> list[ParsedRecord]:
        """Decode the complete lines in ``data``; keeps the incomplete tail."""
        self.stats.bytes_in += len(data)
        records: list[ParsedRecord] = []
        for piece in re.split(rb"([\r\n])", data):
            if piece in (b"\r", b"\n"):
                record = self._close_line()
                if record is not None:
                    records.append(record)
                continue
            if self._overlong:
                self.stats.garbage_bytes += len(piece)
                continue
            self._line += piece
            if len(self._line) > _TEXT_LINE_MAX:
                self.stats.garbage_bytes += len(self._line)
                self.stats.malformed += 1
                self._line.clear()
                self._overlong = True
        return records

    def _close_line(self) -> ParsedRecord | None:
        line = bytes(self._line)
        self._line.clear()
        if self._overlong:
            self._overlong = False
            self.stats.garbage_bytes += 1
            return None
        if not line.strip(b" \t"):
            return None
        record = _parse_text_line(line)
        if record is None:
            self.stats.malformed += 1
            self.stats.garbage_bytes += len(line) + 1
            return None
        self.stats.records += 1
        return record


def _parse_text_line(line: bytes) -> ParsedRecord | None:
    sample = _TEXT_SAMPLE.fullmatch(line)
    if sample is not None:
        active, active_errors = _split_word(int(sample.group(2), 16))
        reference, reference_errors = _split_word(int(sample.group(4), 16))
        return SampleRecord(None, None, active, reference, active_errors, reference_errors, None)
    ack = _TEXT_ACK.fullmatch(line)
    if ack is not None:
        status = 0 if ack.group(1) == b"ok" else int(ack.group(3) or b"255")
        return Ack(ack.group(2).decode("ascii"), min(status, 255))
    info = _TEXT_INFO.fullmatch(line)
    if info is not None:
        fields = dict(item.split(b"=", 1) for item in info.group(1).split())
        try:
            return DeviceInfo(
                protocol_version=int(fields[b"proto"]),
                firmware_version=fields[b"fw"].decode("ascii"),
                serial_number=fields[b"sn"].decode("ascii"),
                rate_hz=int(fields[b"rate"]),
                protocol=Protocol(fields.get(b"mode", b"text").decode("ascii")),
            )
        except (KeyError, ValueError):
            return None
    return None


class StreamParser:
    """Bytes in, records out, for a known protocol or with auto-detection.

    With ``protocol=None`` both decoders run until one of them produces a valid record (a
    CRC-checked frame or a well-formed text line); the parser then locks onto that protocol
    and returns the records held back so far. Never raises on any input.

    Parameters
    ----------
    protocol : Protocol or None
        The wire format, or ``None`` to detect it.
    """

    def __init__(self, protocol: Protocol | None = None) -> None:
        self._decoders: dict[Protocol, FramedDecoder | TextDecoder] = {
            Protocol.FRAMED: FramedDecoder(),
            Protocol.TEXT: TextDecoder(),
        }
        self._protocol = protocol
        self._held: dict[Protocol, list[ParsedRecord]] = {p: [] for p in Protocol}

    @property
    def protocol(self) -> Protocol | None:
        """The protocol in use; ``None`` while still detecting."""
        return self._protocol

    @property
    def stats(self) -> ParserStats:
        """Counters of the decoder in use (the framed one while detecting)."""
        return self._decoders[self._protocol or Protocol.FRAMED].stats

    def discard_partial(self) -> None:
        """Drop partly received frames or lines, e.g. after the port was reopened."""
        for decoder in self._decoders.values():
            decoder.discard_partial()

    def feed(self, data: bytes) -> list[ParsedRecord]:
        """Parse a chunk of bytes; returns the records it completes, in order."""
        if self._protocol is not None:
            return self._decoders[self._protocol].feed(data)
        for protocol, decoder in self._decoders.items():
            self._held[protocol] += decoder.feed(data)
        for protocol in Protocol:
            if self._held[protocol]:
                self._protocol = protocol
                records = self._held[protocol]
                self._held = {p: [] for p in Protocol}
                return records
        return []
