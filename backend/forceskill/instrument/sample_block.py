"""A block of raw scalpel samples as one array: the unit a batch is sent, stored and read in.

A raw sample is the row ``[seq, t_us, active, reference, errors]``: host sequence number,
device time in microseconds (``None`` in the text protocol), the two 28-bit LDC1612 channel
codes and their error bits (``active | reference << 4``). A :class:`SampleBlock` holds the rows
of one batch as five columns; :func:`encode_block` lays them out as bytes (the bridge's binary
message and the ``stream_chunk.block`` column), :func:`decode_block` reads them back, checking
every value with whole-array operations, so a block of 10,000 samples costs microseconds rather
than the milliseconds of a row-by-row parse.

Layout (little-endian, 8 + 21 n bytes for n samples; one valid block has one encoding)::

    b"FSB1"  uint32 n
    seq        int32[n]   0 .. 2^31 - 1, strictly increasing
    t_us       int64[n]   >= 0, or -1 for "no device time"
    active     int32[n]   0 .. 2^28 - 1
    reference  int32[n]   0 .. 2^28 - 1
    errors     uint8[n]
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

MAGIC = b"FSB1"
HEADER = struct.Struct("<4sI")
MAX_SEQ = 2**31 - 1
"""Largest sequence number: the 32-bit INTEGER columns streams are stored in on PostgreSQL."""
CODE_LIMIT = 2**28
NO_TIME = -1
"""``t_us`` of a sample without device time (the text protocol)."""
COLUMNS = (
    ("seq", np.dtype("<i4")),
    ("t_us", np.dtype("<i8")),
    ("active", np.dtype("<i4")),
    ("reference", np.dtype("<i4")),
    ("errors", np.dtype("u1")),
)
BYTES_PER_SAMPLE = sum(dtype.itemsize for _, dtype in COLUMNS)


class SampleBlockError(ValueError):
    """Bytes or rows that are not a valid block, with the reason (and the first bad sample)."""


@dataclass(frozen=True, eq=False)
class SampleBlock:
    """The columns of one batch of raw samples, each of shape (n,), n >= 1; checked on
    construction by :func:`block_from_rows` and :func:`decode_block`."""

    seq: np.ndarray
    t_us: np.ndarray
    active: np.ndarray
    reference: np.ndarray
    errors: np.ndarray

    def __len__(self) -> int:
        return int(self.seq.size)

    @property
    def first_seq(self) -> int:
        return int(self.seq[0])

    @property
    def last_seq(self) -> int:
        return int(self.seq[-1])

    def rows(self) -> list[list[Any]]:
        """The rows ``[seq, t_us, active, reference, errors]`` (``t_us`` None without time)."""
        table = np.column_stack(
            [self.seq, self.t_us, self.active, self.reference, self.errors]
        ).tolist()
        if np.any(self.t_us == NO_TIME):
            for row in table:
                if row[1] == NO_TIME:
                    row[1] = None
        return table

    def times_s(self, sample_rate_hz: float) -> np.ndarray:
        """Seconds of each sample: device time, else ``seq / sample_rate_hz``."""
        return np.where(self.t_us == NO_TIME, self.seq / sample_rate_hz, self.t_us / 1e6)

    def take(self, mask_or_slice: Any) -> SampleBlock:
        """The samples selected by a boolean mask or a slice (possibly none)."""
        return SampleBlock(
            self.seq[mask_or_slice],
            self.t_us[mask_or_slice],
            self.active[mask_or_slice],
            self.reference[mask_or_slice],
            self.errors[mask_or_slice],
        )


def concatenate(blocks: Sequence[SampleBlock]) -> SampleBlock:
    """One block of ``blocks`` in order (their sequence numbers must keep increasing)."""
    return SampleBlock(*(np.concatenate([getattr(b, name) for b in blocks]) for name, _ in COLUMNS))


def encode_block(block: SampleBlock) -> bytes:
    """The bytes of ``block`` (see the module docstring)."""
    parts = [HEADER.pack(MAGIC, len(block))]
    parts += [np.ascontiguousarray(getattr(block, name), t).tobytes() for name, t in COLUMNS]
    return b"".join(parts)


def decode_block(data: bytes, after_seq: int | None = None) -> SampleBlock:
    """The block encoded in ``data``, every value checked; sequence numbers must also lie
    after ``after_seq``.

    Raises
    ------
    SampleBlockError
        Not a block (magic, length), or the first sample with a value out of range.
    """
    if len(data) < HEADER.size:
        raise SampleBlockError("a sample block needs its 8-byte header")
    magic, n = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise SampleBlockError("not a sample block (it must start with FSB1)")
    if n < 1 or len(data) != HEADER.size + n * BYTES_PER_SAMPLE:
        raise SampleBlockError(
            f"a block of {n} samples is {HEADER.size + n * BYTES_PER_SAMPLE} bytes, not {len(data)}"
        )
    columns, offset = [], HEADER.size
    for _, dtype in COLUMNS:
        columns.append(np.frombuffer(data, dtype, n, offset).astype(np.int64))
        offset += n * dtype.itemsize
    block = SampleBlock(*columns)
    check_block(block, after_seq)
    return block


def block_from_rows(rows: Sequence[Sequence[Any]], after_seq: int | None = None) -> SampleBlock:
    """The block of raw rows (``t_us`` None for no device time), every value checked.

    Raises
    ------
    SampleBlockError
        No rows, a row of another width, a value that is not an integer (bools and floats
        included), or the first sample out of range.
    """
    if not rows:
        raise SampleBlockError("a batch needs at least one sample")
    try:
        seq, t_us, active, reference, errors = zip(*rows, strict=True)
    except (ValueError, TypeError):
        bad = next((i for i, r in enumerate(rows) if len(r) != len(COLUMNS)), 0)
        raise SampleBlockError(f"sample {bad} has not the {len(COLUMNS)} fields of a row") from None
    for name, values, optional in (
        ("seq", seq, False),
        ("active", active, False),
        ("reference", reference, False),
        ("errors", errors, False),
        ("t_us", t_us, True),
    ):
        allowed = {int, type(None)} if optional else {int}
        if not set(map(type, values)) <= allowed:
            bad = next(i for i, v in enumerate(values) if type(v) not in allowed)
            kind = "an integer or null" if optional else "an integer"
            raise SampleBlockError(f"sample {bad}: {name} must be {kind} (integers only)")
    if min((t for t in t_us if t is not None), default=0) < 0:
        bad = next(i for i, t in enumerate(t_us) if t is not None and t < 0)
        raise SampleBlockError(f"sample {bad}: t_us must be a non-negative integer or null")
    try:
        block = SampleBlock(
            np.array(seq, dtype=np.int64),
            np.array([NO_TIME if t is None else t for t in t_us], dtype=np.int64),
            np.array(active, dtype=np.int64),
            np.array(reference, dtype=np.int64),
            np.array(errors, dtype=np.int64),
        )
    except OverflowError:
        raise SampleBlockError("a value does not fit a 64-bit integer") from None
    check_block(block, after_seq)
    return block


def check_block(block: SampleBlock, after_seq: int | None = None) -> None:
    """Check every column's range and that sequence numbers increase (after ``after_seq``).

    Raises
    ------
    SampleBlockError
        Naming the first offending sample.
    """
    checks = (
        ((block.seq < 0) | (block.seq > MAX_SEQ), f"sequence number outside 0..{MAX_SEQ}"),
        (block.t_us < NO_TIME, "t_us must be a non-negative integer or null"),
        (
            (block.active < 0)
            | (block.active >= CODE_LIMIT)
            | (block.reference < 0)
            | (block.reference >= CODE_LIMIT)
            | (block.errors < 0)
            | (block.errors > 255),
            "channel codes must be 28-bit, errors 8-bit",
        ),
        (
            np.concatenate([[after_seq is not None and block.seq[0] <= after_seq],
                            np.diff(block.seq) <= 0]),
            "sequence number does not increase",
        ),
    )  # fmt: skip
    for bad, reason in checks:
        if np.any(bad):
            i = int(np.argmax(bad))
            raise SampleBlockError(f"sample {i}: {reason} (seq {int(block.seq[i])})")
