"""Raw scalpel samples of one stream -> stored chunks, incisions and live events.

Both ingest paths (the server reading a serial port, a bridge posting batches) end here. A raw
sample is the row ``[seq, device_time_us, active, reference, errors]``: host sequence number,
device time in microseconds (``None`` in the text protocol), the two 28-bit LDC1612 channel
codes and their error bits (``active | reference << 4``); the pipeline takes them as a
:class:`~forceskill.instrument.sample_block.SampleBlock` (the columns of one batch). It

1. converts the differential counts ``active - reference`` to newtons with the trial's
   calibration (thesis 5.2: about 3752 counts/N for the characterised unit), tares at the
   stream's start and compensates drift between incisions (``instrument.drift``);
2. segments incisions online (``analysis.segmentation``); samples with sensor errors are left
   out of the force and bridged by the segmenter's interpolation like a gap;
3. on :meth:`StreamPipeline.flush`, writes the raw samples as one ``stream_chunk`` block
   (serial path; the bridge path stores blocks before processing them), each finished
   incision as an ``incision`` row (``force_n`` and ``force_n / trial.reference_force_n``),
   the stream's gaps, counters and ``processed_seq``, and marks the trial complete after the
   last incision.

The processing state is a function of the stored rows (and the recorded tare points), so a
pipeline rebuilt after a server restart, or by another server process taking the stream's
lease over, replays the chunks up to ``processed_seq`` and carries on exactly. A tare is
judged when it is requested (:meth:`StreamPipeline.check_tare`, on the live force) and only an
accepted one is recorded; the compensator's own rule for a re-tare window (kept if not quiet)
is a function of the rows, so replay agrees.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.analysis.metrics import force_metrics
from forceskill.analysis.segmentation import Incision as DetectedIncision
from forceskill.analysis.segmentation import (
    IncisionFinished,
    IncisionSegmenter,
    IncisionStarted,
    SegmenterSettings,
    TrialComplete,
)
from forceskill.instrument.calibration import Calibration
from forceskill.instrument.drift import DriftCompensator, DriftSettings, InstrumentWarning
from forceskill.instrument.sample_block import MAX_SEQ as MAX_SEQ  # also a counter's bound
from forceskill.instrument.sample_block import (
    SampleBlock,
    block_from_rows,
    concatenate,
    decode_block,
    encode_block,
)
from forceskill.services.assessment.feedback import decimate
from forceskill.services.catalog.trials import excision_of, side_of
from forceskill.services.errors import Conflict
from forceskill.services.ingest.live import LiveHub
from forceskill.storage.base import utcnow
from forceskill.storage.models import Incision, StreamChunk, Trial, TrialStatus
from forceskill.storage.models_ingest import IngestGap, IngestState, IngestStream

logger = logging.getLogger(__name__)

MAX_STORED_WARNINGS = 50
TARE_CHECK_S = 0.5
"""Seconds of the latest force a tare request is judged on (:meth:`StreamPipeline.check_tare`)."""
Row = Sequence[Any]


class TareRefused(Conflict):
    """A tare asked for while the blade is pressed or the force moves; nothing was changed."""

    code = "tare_refused"


def _recent_samples(sample_rate_hz: float) -> int:
    """Samples kept to send a whole cut: one minute, within 1,000..200,000."""
    return int(min(max(60 * sample_rate_hz, 1_000), 200_000))


class SampleRowError(ValueError):
    """A stream that cannot take samples (its trial needs no more incisions), with the reason."""


@dataclass(frozen=True)
class PipelineSettings:
    """Segmentation choices of one stream, stored with it (``ingest_stream.settings``)."""

    incisions_per_trial: int = 12
    window_samples: int = 120

    def to_dict(self) -> dict[str, int]:
        return {
            "incisions_per_trial": self.incisions_per_trial,
            "window_samples": self.window_samples,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PipelineSettings:
        return cls(
            incisions_per_trial=int(data.get("incisions_per_trial", 12)),
            window_samples=int(data.get("window_samples", 120)),
        )


@dataclass
class Pending:
    """What the next flush writes, with the processing state it reflects."""

    blocks: list[SampleBlock] = field(default_factory=list)
    incisions: list[DetectedIncision] = field(default_factory=list)
    gaps: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[dict[str, Any]] = field(default_factory=list)
    last_seq: int | None = None
    complete: bool = False
    tare_seqs: list[int] = field(default_factory=list)


@dataclass(frozen=True)
class FlushResult:
    """What one flush stored."""

    samples: int
    incisions: int
    completed: bool


def incision_metrics(incision: DetectedIncision, sample_rate_hz: float) -> dict[str, float]:
    """Peak and mean force (N) over the incision's cut (onset to last sample not at rest)."""
    length = min(incision.end_sequence - incision.onset_sequence + 1, incision.profile.size)
    cut = incision.profile[: max(length, 2)]
    metrics = force_metrics(cut[None, :], 1.0 / sample_rate_hz)
    return {"peak_n": metrics.peak_force, "mean_n": metrics.mean_force}


class StreamPipeline:
    """Calibrate, tare, compensate and segment one stream; store it on flush.

    Parameters
    ----------
    stream : IngestStream
        The stream's row (its id, trial, calibration, incision offset and settings are read).
    trial : Trial
        The trial recorded into (reference force and sample rate).
    hub : LiveHub or None
        Where live events go; ``None`` for no live output.
    """

    def __init__(self, stream: IngestStream, trial: Trial, hub: LiveHub | None) -> None:
        self.stream_pk = stream.id
        self.stream_id = stream.stream_id
        self.trial_id = trial.id
        self.sample_rate_hz = trial.sample_rate_hz
        self.reference_force_n = trial.reference_force_n
        self.hub = hub
        self.settings = PipelineSettings.from_dict(stream.settings)
        self.incision_offset = stream.incision_offset
        self.tare_seqs: list[int] = list(stream.settings.get("tare_seqs", []))
        calibration = Calibration(stream.sensitivity_counts_per_n, stream.offset_counts)
        self.compensator = DriftCompensator(
            calibration, DriftSettings(sample_rate_hz=self.sample_rate_hz)
        )
        remaining = self.settings.incisions_per_trial - self.incision_offset
        if remaining < 1:
            raise SampleRowError(
                f"trial {trial.label} already has {self.incision_offset} incisions; "
                f"it needs no more (incisions_per_trial={self.settings.incisions_per_trial})"
            )
        self.segmenter = IncisionSegmenter(
            SegmenterSettings(
                sample_rate_hz=self.sample_rate_hz,
                window_samples=self.settings.window_samples,
                incisions_per_trial=remaining,
            )
        )
        self.last_seq: int | None = None
        self.stored_seq: int | None = None
        """The ``processed_seq`` this state was last written (or rebuilt) at."""
        self.complete = False
        self.sensor_errors = 0
        self.last_active = time.monotonic()
        """When (monotonic) a force beyond the rest band (the onset threshold) last arrived."""
        self._pending = Pending()
        self._completion: dict[str, Any] | None = None
        self._stored_incisions = 0
        self._applied_tares = 0
        self._live = True
        self._rate_window: deque[tuple[float, int]] = deque()
        self._recent: deque[tuple[int, float]] = deque(maxlen=_recent_samples(self.sample_rate_hz))

    # -- processing ----------------------------------------------------------------------

    def feed_rows(self, rows: Sequence[Row]) -> None:
        """Process raw rows read from a serial port and queue them for storage (see
        :meth:`feed`); no rows, nothing to do.

        Raises
        ------
        SampleBlockError
            A row out of range (see :func:`~forceskill.instrument.sample_block.block_from_rows`).
        """
        if rows:
            self.feed(block_from_rows(rows))

    def feed(self, block: SampleBlock, *, store: bool = True) -> None:
        """Process a checked block of raw samples; queue it for storage if ``store``.

        The bridge path stores (and acknowledges) blocks before they are processed, so it
        feeds them with ``store=False``.
        """
        if store:
            self._pending.blocks.append(block)
        self.last_seq = block.last_seq
        self._note_rate(len(block))
        start = 0
        for cut in self._tare_cuts(block):
            self._process(block.take(slice(start, cut)))
            self._retare_now()
            start = cut
        self._process(block.take(slice(start, None)))

    def add_gap(self, first_missing: int, count: int, reason: str, estimated: bool) -> None:
        """Record lost samples (stored on the next flush) and tell live clients."""
        gap = {
            "first_missing": first_missing,
            "count": count,
            "reason": reason,
            "estimated": estimated,
        }
        self._pending.gaps.append(gap)
        self.publish({"type": "gap", **gap})

    def adopt_tares(self, stored: Sequence[int]) -> None:
        """Also apply the tares stored with the stream (requested through another process)."""
        if not set(stored) <= set(self.tare_seqs):
            self.tare_seqs = sorted({*self.tare_seqs, *stored})

    def check_tare(self) -> None:
        """Refuse a tare that would zero a load: the latest ``TARE_CHECK_S`` of tared force must
        be steady (std within the tare window's quiet limit) and not pressed (mean at most
        ``max_tare_load_n`` above the current zero). A force far below zero passes: the zero
        was taken under load and this tare, at rest, corrects it. Without samples yet there is
        nothing to judge (the stream's first samples are its tare window anyway).

        Raises
        ------
        TareRefused
            With the force, its spread and both limits in the details.
        """
        limits = self.compensator.settings
        n = max(2, round(TARE_CHECK_S * self.sample_rate_hz))
        recent = [f for _, f in list(self._recent)[-n:]]  # one C-level copy: the bridge
        # worker may be feeding meanwhile
        if not recent:
            return
        mean = sum(recent) / len(recent)
        spread = math.sqrt(sum((f - mean) ** 2 for f in recent) / len(recent))
        moving = spread > limits.quiet_std_n
        pressed = mean > limits.max_tare_load_n
        if not (moving or pressed):
            return
        raise TareRefused(
            f"tare refused: over the last {TARE_CHECK_S:g} s the force was {mean:+.2f} N "
            f"(a tare allows at most {limits.max_tare_load_n:g} N above the zero) and varied by "
            f"{spread:.2f} N (at most {limits.quiet_std_n:g} N): the blade is pressed or still "
            "moving. Nothing was changed; lift the scalpel off the pad, hold it still and tare "
            "again",
            details={
                "reasons": [
                    *(["pressed"] if pressed else []),
                    *(["moving"] if moving else []),
                ],
                "force_n": round(mean, 4),
                "std_n": round(spread, 4),
                "max_force_n": limits.max_tare_load_n,
                "max_std_n": limits.quiet_std_n,
                "window_s": TARE_CHECK_S,
            },
        )

    def request_tare(self) -> int:
        """Re-tare from the next sample on, if :meth:`check_tare` allows it; returns the
        sequence number it applies from.

        Raises
        ------
        TareRefused
            The recent force is pressed or moving; no tare is recorded.
        """
        self.check_tare()
        at = 0 if self.last_seq is None else self.last_seq + 1
        self.tare_seqs.append(at)
        return at

    @property
    def rate_hz(self) -> float | None:
        """Samples per second over the last two seconds of arrival time."""
        if len(self._rate_window) < 2:
            return None
        span = self._rate_window[-1][0] - self._rate_window[0][0]
        count = sum(n for _, n in list(self._rate_window)[1:])
        return count / span if span > 0 else None

    def _note_rate(self, n: int) -> None:
        now = time.monotonic()
        self._rate_window.append((now, n))
        while self._rate_window and now - self._rate_window[0][0] > 2.0:
            self._rate_window.popleft()

    def _tare_cuts(self, block: SampleBlock) -> list[int]:
        """Positions in ``block`` before which a recorded tare applies."""
        cuts = []
        while self._applied_tares < len(self.tare_seqs):
            at = self.tare_seqs[self._applied_tares]
            position = int(np.searchsorted(block.seq, at))
            if position == len(block):
                break
            cuts.append(position)
            self._applied_tares += 1
        return cuts

    def _retare_now(self) -> None:
        self.compensator.retare()
        self.publish({"type": "tare", "seq": self.last_seq})

    def _process(self, block: SampleBlock) -> None:
        good = block.take(block.errors == 0)
        self.sensor_errors += len(block) - len(good)
        if not len(good):
            return
        seq, codes = good.seq, np.column_stack([good.active, good.reference])
        chunk = self.compensator.push(good.active - good.reference, codes)
        for warning in chunk.warnings:
            self._warn(warning, int(seq[min(warning.sample_index, seq.size - 1)]))
        self._recent.extend(zip(seq.tolist(), chunk.newtons.tolist(), strict=True))
        if np.any(np.abs(chunk.newtons) >= self.segmenter.settings.onset_n):
            self.last_active = time.monotonic()  # someone cuts: the session is not abandoned
        if self._live and self.hub is not None:
            t = good.times_s(self.sample_rate_hz).tolist()
            newtons = chunk.newtons.tolist()
            self.hub.publish_samples(self.trial_id, seq.tolist(), t, newtons, self.stream_id)
        if self.complete:
            return
        for event in self.segmenter.push(chunk.newtons, seq):
            self._on_segmentation(event)

    def _warn(self, warning: InstrumentWarning, seq: int) -> None:
        self.warn(warning.kind, warning.message, seq=seq, value=warning.value)

    def warn(
        self, kind: str, message: str, *, seq: int | None = None, value: float = 0.0, **live: Any
    ) -> None:
        """Store a warning with the stream (on the next flush) and push it with ``live`` keys."""
        at = seq if seq is not None else (self.last_seq if self.last_seq is not None else 0)
        entry = {"kind": kind, "seq": at, "value": float(value), "message": message}
        self._pending.warnings.append(entry)
        self.publish({"type": "warning", **entry, **live})

    def _on_segmentation(self, event: IncisionStarted | IncisionFinished | TrialComplete) -> None:
        if isinstance(event, IncisionStarted):
            index = self.incision_offset + event.number
            self.publish(
                {
                    "type": "incision_started",
                    "index": index,
                    "side": side_of(index).value,
                    "excision": excision_of(index),
                    "onset_seq": event.onset_sequence,
                }
            )
        elif isinstance(event, IncisionFinished):
            incision = event.incision
            if incision.number > self._stored_incisions:
                self._pending.incisions.append(incision)
            index = self.incision_offset + incision.number
            self.publish(
                {
                    "type": "incision",
                    "index": index,
                    "side": side_of(index).value,
                    "excision": excision_of(index),
                    "onset_seq": incision.onset_sequence,
                    "end_seq": incision.end_sequence,
                    "duration_s": incision.duration_s,
                    "truncated": incision.truncated,
                    "filled_samples": incision.filled_samples,
                    "profile_n": self._whole_cut(incision),
                    **incision_metrics(incision, self.sample_rate_hz),
                }
            )
        else:
            self.complete = True
            self._completion = {
                "type": "trial_complete",
                "incisions": self.incision_offset + len(event.incisions),
            }

    def announce_completion(self) -> None:
        """Push ``trial_complete`` live, once; called after the commit that marked the trial
        complete, so a page reading the trial on this message finds it complete."""
        if self._completion is not None:
            self.publish(self._completion)
            self._completion = None

    def _whole_cut(self, incision: DetectedIncision) -> list[float]:
        """The force from onset to end (not only the stored window), at most 400 points."""
        onset, end = incision.onset_sequence, incision.end_sequence
        cut = [f for s, f in self._recent if onset <= s <= end]
        return decimate(cut if cut else incision.profile)

    def publish(self, message: dict[str, Any]) -> None:
        if self._live and self.hub is not None:
            self.hub.publish(self.trial_id, {**message, "trial_id": self.trial_id})

    # -- storage -------------------------------------------------------------------------

    def replay(self, session: Session) -> int:
        """Rebuild the state from the stream's processed chunks (no output); returns samples.

        Chunks stored after ``processed_seq`` are left for :meth:`feed` (bridge streams
        store before they process).
        """
        stream = session.get(IngestStream, self.stream_pk)
        assert stream is not None
        self._stored_incisions = stream.incisions
        self.stored_seq = stream.processed_seq
        if stream.processed_seq is None:
            return 0
        self._live = False
        replayed = 0
        try:
            chunks = session.scalars(
                select(StreamChunk)
                .where(
                    StreamChunk.stream_id == self.stream_id,
                    StreamChunk.first_seq <= stream.processed_seq,
                )
                .order_by(StreamChunk.first_seq)
            )
            for chunk in chunks:
                block = decode_block(chunk.block)
                self.feed(block, store=False)
                replayed += len(block)
        finally:
            self._live = True
            self._pending = Pending()
        self._rate_window.clear()
        return replayed

    def has_pending(self) -> bool:
        """Whether a flush would write anything."""
        p = self._pending
        return bool(p.blocks or p.incisions or p.gaps or p.warnings)

    def take_pending(self) -> Pending:
        """Hand over what is pending (for :meth:`write`, possibly on another thread)."""
        pending, self._pending = self._pending, Pending()
        pending.last_seq = self.last_seq
        pending.complete = self.complete
        pending.tare_seqs = list(self.tare_seqs)
        return pending

    def flush(self, session: Session, counters: dict[str, int] | None = None) -> FlushResult:
        """Write what is pending into ``session``; see :meth:`write`."""
        return self.write(session, self.take_pending(), counters)

    def write(
        self, session: Session, pending: Pending, counters: dict[str, int] | None = None
    ) -> FlushResult:
        """Write ``pending`` into ``session`` (the caller commits); returns what it wrote.

        Parameters
        ----------
        session : Session
            An open session; the caller commits it, and must discard this pipeline if the
            commit fails (its state is then ahead of the database).
        pending : Pending
            From :meth:`take_pending`.
        counters : dict, optional
            Reader counters to store on the stream (``crc_errors``, ``garbage_bytes``, ...).
        """
        block = concatenate(pending.blocks) if pending.blocks else None
        if block is not None:
            session.add(
                StreamChunk(
                    trial_id=self.trial_id,
                    stream_id=self.stream_id,
                    first_seq=block.first_seq,
                    last_seq=block.last_seq,
                    n_samples=len(block),
                    block=encode_block(block),
                )
            )
        for incision in pending.incisions:
            self._store_incision(session, incision)
        for gap in pending.gaps:
            session.add(IngestGap(stream_pk=self.stream_pk, **gap))
        session.flush()
        # the stream row last, locked until the commit: batches stored meanwhile (by any
        # process) are neither overwritten nor kept waiting while the rows above are written
        stream = session.get(
            IngestStream, self.stream_pk, with_for_update=True, populate_existing=True
        )
        trial = session.get(Trial, self.trial_id)
        assert stream is not None and trial is not None
        if block is not None:
            stream.samples += len(block)
            stream.last_seq = block.last_seq
        if pending.incisions:
            stream.incisions = pending.incisions[-1].number
        stream.processed_seq = self.stored_seq = pending.last_seq
        stream.dropped_samples += sum(g["count"] for g in pending.gaps)
        if pending.warnings:
            stream.warnings = [*stream.warnings, *pending.warnings][-MAX_STORED_WARNINGS:]
        for name, value in (counters or {}).items():
            setattr(stream, name, value)
        stored_tares = stream.settings.get("tare_seqs", [])
        if not set(pending.tare_seqs) <= set(stored_tares):  # keep tares stored meanwhile
            tares = sorted({*stored_tares, *pending.tare_seqs})
            stream.settings = {**stream.settings, "tare_seqs": tares}
        stream.updated_at = utcnow()
        completed = pending.complete and stream.state is not IngestState.COMPLETE
        if completed:
            stream.state = IngestState.COMPLETE
            stream.ended_at = utcnow()
            if trial.status is TrialStatus.RECORDING:
                trial.status = TrialStatus.COMPLETE
        session.flush()
        return FlushResult(0 if block is None else len(block), len(pending.incisions), completed)

    def _store_incision(self, session: Session, incision: DetectedIncision) -> None:
        index = self.incision_offset + incision.number
        force = [float(f) for f in incision.profile]
        session.add(
            Incision(
                trial_id=self.trial_id,
                index=index,
                excision_number=excision_of(index),
                side=side_of(index),
                sample_rate_hz=self.sample_rate_hz,
                force_n=force,
                force_normalised=[f / self.reference_force_n for f in force],
                first_seq=incision.onset_sequence,
            )
        )
        self._stored_incisions = incision.number
