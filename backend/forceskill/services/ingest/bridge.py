"""Bridge batches: each stored exactly once, acknowledged only after the commit.

``forceskill bridge`` posts batches ``{stream_id, trial_id, first_seq, samples, gaps}``, as
binary messages (:func:`binary_batch`: a JSON header and the samples as one block, read with
whole-array operations) or as JSON text (``samples`` as rows); a batch is stored as one block
either way and identified by ``(stream_id, first_seq)``. The stream stays consistent whatever
arrives:

* a resend (same ``first_seq``, same samples) is acknowledged as a duplicate, changing nothing;
  the same ``first_seq`` with different samples is refused as a conflict, changing nothing;
* a gap that is stored already (or lies inside stored gaps) is skipped, so repeating one is
  idempotent; a gap that overlaps stored or sent samples is refused; a gap may arrive after
  later samples (the bridge drops its oldest unacknowledged batch when its buffer overflows);
* a forward jump of sequence numbers that no gap covers is recorded as a gap with reason
  ``unreported`` (and a warning): every sequence number of a stream is either a stored sample
  or inside a recorded gap;
* the credential the socket was opened with is re-read in the storing transaction, and the
  caller's right to the stream's trial re-decided with the account as it stands now (role,
  cohort, subject link, the trial's subject), so no batch is stored after a revocation or an
  access change committed by any server process.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from forceskill.instrument.sample_block import (
    SampleBlock,
    SampleBlockError,
    block_from_rows,
    encode_block,
)
from forceskill.services.accounts.access import Principal, can_read_subject
from forceskill.services.accounts.socket_auth import SocketCredential, current_principal
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.ingest.devices import calibration_for_device
from forceskill.services.ingest.pipeline import MAX_STORED_WARNINGS, Row
from forceskill.services.ingest.registry import IngestRegistry
from forceskill.services.ingest.streams import new_stream, trial_for_ingest
from forceskill.storage.base import utcnow
from forceskill.storage.engine import transaction
from forceskill.storage.models import StreamChunk
from forceskill.storage.models_ingest import IngestGap, IngestSource, IngestState, IngestStream

UNREPORTED = "unreported"

MAX_BATCH_SAMPLES = 10_000
"""Most samples in one bridge batch (the bridge sends 250 by default)."""

MAX_MESSAGE_BYTES = 1 << 20
"""Largest WebSocket message the server reads (a full JSON batch of 10,000 rows at their
widest, about 65 bytes each, plus 1,000 gaps is under 0.8 MiB; a binary one 0.2 MiB)."""


BINARY_LENGTH = struct.Struct("<I")


def binary_batch(header: dict[str, Any], block: SampleBlock) -> bytes:
    """A binary bridge message: the header's JSON length (uint32, little-endian), the header
    (a JSON batch without ``samples``), then the samples as one block."""
    text = json.dumps(header, separators=(",", ":")).encode()
    return BINARY_LENGTH.pack(len(text)) + text + encode_block(block)


def split_binary_batch(message: bytes) -> tuple[bytes, bytes]:
    """(header JSON, block bytes) of a binary bridge message (see :func:`binary_batch`).

    Raises
    ------
    InvalidInput
        Too short for the header length it announces.
    """
    if len(message) < BINARY_LENGTH.size:
        raise InvalidInput("a binary batch starts with its header's length")
    (length,) = BINARY_LENGTH.unpack_from(message)
    end = BINARY_LENGTH.size + length
    if end > len(message):
        raise InvalidInput("a binary batch is shorter than the header it announces")
    return message[BINARY_LENGTH.size : end], message[end:]


@dataclass(frozen=True)
class BatchAck:
    """The answer to one bridge batch: stored now, or stored before (a resend)."""

    stream_id: str
    first_seq: int
    n_samples: int
    duplicate: bool


def accept_batch(
    registry: IngestRegistry,
    principal: Principal,
    *,
    stream_id: str,
    trial_id: int,
    first_seq: int,
    samples: SampleBlock | Sequence[Row],
    gaps: Sequence[dict[str, Any]] = (),
    device: dict[str, Any] | None = None,
    counters: dict[str, int] | None = None,
    credential: SocketCredential | None = None,
) -> BatchAck:
    """Store one bridge batch exactly once; returns after the commit (then it is processed).

    ``samples`` is a checked block (a binary batch) or raw rows (a JSON batch), which are
    checked here; either way the batch is stored as one block.

    Raises
    ------
    NotAuthenticated
        The socket's credential has been revoked or its session ended (nothing stored).
    NotFound, Forbidden, Conflict
        Unknown or foreign trial; a stream of another trial, or one that ended; a batch that
        differs from the stored batch with the same ``first_seq``.
    InvalidInput
        Malformed samples or gaps (the batch is not stored).
    """
    try:  # before the stream row is locked: nothing waits on it
        block = samples if isinstance(samples, SampleBlock) else block_from_rows(samples)
    except SampleBlockError as exc:
        raise InvalidInput(f"batch at seq {first_seq}: {exc}") from None
    if block.first_seq != first_seq:
        raise InvalidInput("a batch needs samples, the first one at first_seq")
    batch = _Batch(
        stream_id, trial_id, first_seq, block, encode_block(block), gaps, device or {}, counters
    )
    with registry.stream_lock(stream_id):
        try:
            stored = _store(registry, principal, batch, credential)
        except IntegrityError:
            # another process created this stream or stored this batch in the same instant;
            # its commit is visible now, so the second attempt answers duplicate or conflict
            stored = _store(registry, principal, batch, credential)
    if stored.ack.duplicate:
        return stored.ack
    for gap in stored.gaps:
        registry.hub.publish(stored.trial_id, {"type": "gap", "trial_id": stored.trial_id, **gap})
    registry.process_soon(stream_id)
    return stored.ack


@dataclass(frozen=True)
class _Batch:
    """One bridge batch as received."""

    stream_id: str
    trial_id: int
    first_seq: int
    samples: SampleBlock
    encoded: bytes
    gaps: Sequence[dict[str, Any]]
    device: dict[str, Any]
    counters: dict[str, int] | None


@dataclass(frozen=True)
class _Stored:
    """What one storing transaction did: the answer, the new gaps, the stream's trial."""

    ack: BatchAck
    gaps: list[dict[str, Any]]
    trial_id: int


def _store(
    registry: IngestRegistry,
    principal: Principal,
    batch: _Batch,
    credential: SocketCredential | None,
) -> _Stored:
    """Store ``batch`` in one transaction with the stream row locked (``FOR UPDATE`` on
    PostgreSQL; SQLite's write lock), so batches of one stream arriving at several server
    processes are checked and stored one after the other against committed state."""
    with transaction(registry.session_factory) as session:
        if credential is not None:  # the caller as committed now, not as when the socket opened
            principal = current_principal(session, credential)
        stream = session.scalar(
            select(IngestStream).where(IngestStream.stream_id == batch.stream_id).with_for_update()
        )
        if stream is None:
            trial = trial_for_ingest(session, principal, batch.trial_id)
            stream = new_stream(
                session,
                principal,
                trial,
                calibration_for_device(
                    session,
                    batch.device.get("serial_number"),
                    batch.device.get("firmware_version"),
                ),
                stream_id=batch.stream_id,
                source=IngestSource.BRIDGE,
                settings=registry.default_settings,
                port=batch.device.get("port"),
                protocol=batch.device.get("protocol"),
            )
        else:
            _check_stream(session, principal, stream, batch.trial_id)
        ack = BatchAck(batch.stream_id, batch.first_seq, len(batch.samples), duplicate=False)
        # a batch after every stored sample is new: only one that is not can be a resend
        resend = stream.last_seq is not None and batch.first_seq <= stream.last_seq
        stored = resend and session.scalar(
            select(StreamChunk).where(
                StreamChunk.stream_id == batch.stream_id, StreamChunk.first_seq == batch.first_seq
            )
        )
        if stored:
            if bytes(stored.block) != batch.encoded:
                raise Conflict(
                    f"the batch at seq {batch.first_seq} differs from the one stored with that "
                    "first_seq; nothing was changed"
                )
            return _Stored(replace(ack, duplicate=True), [], stream.trial_id)
        if stream.last_seq is not None and batch.first_seq <= stream.last_seq:
            raise InvalidInput(
                f"batch at seq {batch.first_seq}: sample 0: sequence number {batch.first_seq} "
                f"does not increase (seq {stream.last_seq} is stored)"
            )
        new_gaps = _reconcile_gaps(session, stream, batch.samples, batch.gaps)
        _store_batch(session, stream, batch, new_gaps)
        return _Stored(ack, new_gaps, stream.trial_id)


def _covered(start: int, end: int, ranges: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """The parts of ``start..end`` (inclusive) outside the sorted, disjoint ``ranges``."""
    left = []
    for first, last in ranges:
        if last < start or first > end:
            continue
        if first > start:
            left.append((start, first - 1))
        start = max(start, last + 1)
        if start > end:
            return left
    return [*left, (start, end)] if start <= end else left


def _reconcile_gaps(
    session: Session, stream: IngestStream, block: SampleBlock, gaps: Sequence[dict[str, Any]]
) -> list[dict[str, Any]]:
    """The gaps to store with this batch: the reported new ones plus unreported jumps (the
    stored gaps are read only if there is either)."""
    after = -1 if stream.last_seq is None else stream.last_seq
    seqs = block.seq
    previous = np.concatenate([[after], seqs[:-1]])
    jumps = np.flatnonzero(seqs > previous + 1)  # a jump from "nothing stored" is no jump
    if stream.last_seq is None:
        jumps = jumps[jumps > 0]
    if not gaps and not jumps.size:
        return []
    stored = sorted(
        (g.first_missing, g.first_missing + g.count - 1)
        for g in session.scalars(select(IngestGap).where(IngestGap.stream_pk == stream.id))
    )
    first_stored = session.scalar(
        select(func.min(StreamChunk.first_seq)).where(StreamChunk.stream_id == stream.stream_id)
    )  # a gap before it is a loss from the stream's start (the bridge's buffer overflowed)
    accepted: list[dict[str, Any]] = []
    for gap in sorted(gaps, key=lambda g: g["first_missing"]):
        first, last = gap["first_missing"], gap["first_missing"] + gap["count"] - 1
        uncovered = _covered(first, last, stored)
        if not uncovered:
            continue  # a repeat of what is stored: idempotent
        if uncovered != [(first, last)]:
            raise Conflict(f"the gap at seq {first}..{last} overlaps a stored gap")
        if first <= after and (first_stored is None or last >= first_stored):
            raise Conflict(f"the gap at seq {first}..{last} overlaps stored samples")
        if np.any((seqs >= first) & (seqs <= last)):
            raise InvalidInput(f"the gap at seq {first}..{last} overlaps samples of this batch")
        if accepted and first <= accepted[-1]["first_missing"] + accepted[-1]["count"] - 1:
            raise InvalidInput(f"the gap at seq {first} overlaps another gap of this batch")
        accepted.append({"estimated": False, **gap})
    known = sorted(
        stored + [(g["first_missing"], g["first_missing"] + g["count"] - 1) for g in accepted]
    )
    for k in jumps.tolist():
        for first, last in _covered(int(previous[k]) + 1, int(seqs[k]) - 1, known):
            accepted.append(
                {
                    "first_missing": first,
                    "count": last - first + 1,
                    "reason": UNREPORTED,
                    "estimated": False,
                }
            )
    return sorted(accepted, key=lambda g: g["first_missing"])


def _store_batch(
    session: Session, stream: IngestStream, batch: _Batch, gaps: Sequence[dict[str, Any]]
) -> None:
    """The batch as one chunk (its block), its gaps and the stream's counters."""
    samples, counters = batch.samples, batch.counters
    session.add(
        StreamChunk(
            trial_id=stream.trial_id,
            stream_id=stream.stream_id,
            first_seq=samples.first_seq,
            last_seq=samples.last_seq,
            n_samples=len(samples),
            block=batch.encoded,
        )
    )
    for gap in gaps:
        session.add(IngestGap(stream_pk=stream.id, **gap))
    unreported = [g for g in gaps if g["reason"] == UNREPORTED]
    if unreported:
        stream.warnings = [
            *stream.warnings,
            *(
                {
                    "kind": "unreported_gap",
                    "seq": g["first_missing"],
                    "value": float(g["count"]),
                    "message": f"{g['count']} samples from seq {g['first_missing']} are missing "
                    "and the bridge did not report them; recorded as a gap",
                }
                for g in unreported
            ),
        ][-MAX_STORED_WARNINGS:]
    stream.samples += len(samples)
    stream.last_seq = samples.last_seq
    stream.dropped_samples += sum(g["count"] for g in gaps)
    for name, value in (counters or {}).items():
        setattr(stream, name, value)
    stream.updated_at = utcnow()


def _check_stream(
    session: Session, principal: Principal, stream: IngestStream, trial_id: int
) -> None:
    """A stored stream takes batches for its own trial, from a caller who may record into it,
    while it runs. Any other batch is answered about the batch's trial as for a new stream (404
    when the caller may not record into it), else as a stream of another trial: never naming
    the stream's trial, so a stream of a hidden trial reads like one of a visible other trial."""
    foreign = not can_read_subject(session, principal, stream.trial.subject)
    if stream.trial_id != trial_id or foreign:
        trial_for_ingest(session, principal, trial_id)
        raise Conflict(f"stream {stream.stream_id} records another trial; start a new stream")
    if stream.state in (IngestState.STOPPED, IngestState.FAILED):
        raise Conflict(f"stream {stream.stream_id} was {stream.state.value}; start a new one")
