"""Incision detection in a continuous, calibrated force stream (thesis section 5.4.1).

In the thesis each participant made 6 elliptical excisions, each an upper and a lower cut,
giving 12 force profiles per trial, time-aligned at onset and cropped to a fixed length
(120 samples = 4 s at 30 Hz). This module finds those profiles in a live stream.

Detection uses two thresholds (hysteresis) on the tared force ``f`` in newtons, averaged over
the last ``smoothing_s`` (0.1 s, 3 samples at 30 Hz) so that rest noise of 0.05 N does not
break a rest; profiles keep the raw samples:

* onset: ``f > onset_n`` for ``onset_min_s``. The profile is aligned at the *foot* of that
  rise, the first sample of the run of samples with ``f > end_n`` that contains the crossing
  (at most ``max_lead_s`` before the crossing), and starts ``pre_onset_s`` earlier still:
  the reference profiles open with a few samples at rest before the force rises, and 0.2 s
  (6 samples at 30 Hz) of lead-in puts the median onset exactly at their first sample. The
  window never reaches back to the sample that ended the previous incision (the detector
  keeps no history across an end), so incisions never overlap;
* end: ``|f| < end_n`` for ``end_min_s``. The absolute value matters: the cohort has long
  negative phases (blade dragged back) that belong to the cut.

Each incision's profile is the ``window_samples`` samples from its onset. When the end is
confirmed before the window is full, the samples seen so far (the cut and its rest tail) are
kept and the rest of the window is zero, the tared rest force. Longer incisions are cut to the
window (``truncated``). Incisions are numbered 1, 2, ... in order: odd numbers are upper
cuts, even numbers lower cuts, excision ``(number + 1) // 2``; the trial completes after
``incisions_per_trial`` incisions and later samples are ignored until :meth:`reset`.

Why the defaults: the reference cohort (normalised profiles scaled to a 4 N peak) interrupts
cuts for up to 1.4 s with ``|f| < 0.15 N`` and peaks at 0.8 N or more, so ``end_min_s = 1.5``
keeps every reference cut whole and ``onset_n = 0.5`` finds every cut; pauses between cuts
must therefore last longer than 1.5 s (shorter pauses merge neighbouring cuts; with
``end_min_s = 0.9`` pauses of 1-2 s work, but the longest reference interruptions then split a
cut). ``end_n = 0.15 N`` is 3 standard deviations of the thesis unit's noise (0.58 % of 9.8 N
is 0.057 N, at full load), 5 after the 3-sample average.

Sequence numbers: samples carry increasing, unwrapped sequence numbers (the reader's host
sequence numbers, continuous over reconnects, with lost samples missing); a gap of up to
``max_fill_s`` is filled by linear interpolation (counted in ``filled_samples``), a longer
gap ends the open incision with the samples it has and restarts detection; samples with a
sequence number already seen are ignored (counted in ``ignored_samples``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

Side = Literal["upper", "lower"]


class SegmentationError(ValueError):
    """Invalid segmenter settings or input samples, with the reason."""


@dataclass(frozen=True)
class SegmenterSettings:
    """Thresholds (newtons), durations (seconds) and sizes of incision detection."""

    sample_rate_hz: float = 30.0
    onset_n: float = 0.5
    onset_min_s: float = 0.1
    end_n: float = 0.15
    end_min_s: float = 1.5
    max_lead_s: float = 1.0
    pre_onset_s: float = 0.2
    window_samples: int = 120
    incisions_per_trial: int = 12
    max_fill_s: float = 2.0
    smoothing_s: float = 0.1

    def __post_init__(self) -> None:
        for name in ("sample_rate_hz", "onset_n", "end_n"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0:
                raise SegmentationError(f"{name} must be a positive number, got {value!r}")
        for name in (
            "onset_min_s",
            "end_min_s",
            "max_lead_s",
            "pre_onset_s",
            "max_fill_s",
            "smoothing_s",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise SegmentationError(f"{name} must be >= 0 seconds, got {value!r}")
        if self.onset_n <= self.end_n:
            raise SegmentationError(
                f"onset_n ({self.onset_n} N) must exceed end_n ({self.end_n} N) for hysteresis"
            )
        for name in ("window_samples", "incisions_per_trial"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise SegmentationError(f"{name} must be a positive integer, got {value!r}")

    def samples(self, seconds: float) -> int:
        """A duration in samples at this rate, at least 1."""
        return max(1, round(seconds * self.sample_rate_hz))


def side_of(number: int) -> Side:
    """Side of the 1-based incision ``number``: upper first, then alternating."""
    return "upper" if number % 2 == 1 else "lower"


def excision_of(number: int) -> int:
    """Excision (ellipse) of the 1-based incision ``number``: 1, 1, 2, 2, 3, ..."""
    return (number + 1) // 2


@dataclass(frozen=True, eq=False)
class Incision:
    """One detected incision.

    Attributes
    ----------
    number : int
        1-based position in the trial; ``side`` and ``excision`` follow from it.
    onset_sequence, end_sequence : int
        Sequence numbers of the first sample and of the last sample not at rest (the
        averaging delay of ``smoothing_s`` removed).
    profile : ndarray, shape (window_samples,)
        Force from onset in newtons, zero after a confirmed end; read-only.
    duration_s : float
        From onset to the last sample not at rest.
    truncated : bool
        Whether the incision lasted longer than the window.
    filled_samples : int
        Samples of the window interpolated across sequence gaps.
    """

    number: int
    side: Side
    excision: int
    onset_sequence: int
    end_sequence: int
    profile: NDArray[np.float64] = field(repr=False)
    duration_s: float
    truncated: bool
    filled_samples: int


@dataclass(frozen=True)
class IncisionStarted:
    """An onset was confirmed; the profile follows in :class:`IncisionFinished`."""

    number: int
    side: Side
    excision: int
    onset_sequence: int


@dataclass(frozen=True)
class IncisionFinished:
    """An incision's end was confirmed (or the stream ended or broke during it)."""

    incision: Incision


@dataclass(frozen=True)
class TrialComplete:
    """The trial has its ``incisions_per_trial`` incisions."""

    incisions: tuple[Incision, ...]


SegmentationEvent = IncisionStarted | IncisionFinished | TrialComplete


class IncisionSegmenter:
    """Online incision detector: push samples, receive events (see the module docstring).

    Parameters
    ----------
    settings : SegmenterSettings, optional
        Thresholds and durations; the defaults are for the thesis' unit at 30 Hz.
    """

    def __init__(self, settings: SegmenterSettings | None = None) -> None:
        self.settings = settings or SegmenterSettings()
        self.reset()

    def reset(self) -> None:
        """Forget everything and wait for the first incision of a new trial."""
        s = self.settings
        self._onset_samples = s.samples(s.onset_min_s)
        self._end_samples = s.samples(s.end_min_s)
        self._lead_samples = round(s.max_lead_s * s.sample_rate_hz)
        self._pre_samples = round(s.pre_onset_s * s.sample_rate_hz)
        self._max_fill = round(s.max_fill_s * s.sample_rate_hz)
        self._incisions: list[Incision] = []
        self._next_sequence: int | None = None
        self._last_value = 0.0
        self.ignored_samples = 0
        self._restart_detection()

    def _restart_detection(self) -> None:
        """Back to rest with no history (start of stream or after a long gap)."""
        self._recent: deque[float] = deque(maxlen=self.settings.samples(self.settings.smoothing_s))
        self._history: deque[tuple[int, float, bool]] = deque(
            maxlen=self._pre_samples + self._lead_samples + self._onset_samples
        )
        self._foot: int | None = None
        self._crossing: int | None = None
        self._above = 0
        self._window: list[float] | None = None
        self._filled = 0
        self._onset = 0
        self._last_active = 0
        self._rest_run = 0

    @property
    def incisions(self) -> tuple[Incision, ...]:
        """Incisions finished so far, in order."""
        return tuple(self._incisions)

    @property
    def complete(self) -> bool:
        """Whether the trial has all its incisions."""
        return len(self._incisions) >= self.settings.incisions_per_trial

    @property
    def active(self) -> bool:
        """Whether an incision has started and not yet finished."""
        return self._window is not None

    def push(
        self, newtons: ArrayLike, sequence: ArrayLike | None = None
    ) -> list[SegmentationEvent]:
        """Feed tared force samples; returns the events they caused, in order.

        Parameters
        ----------
        newtons : array_like, shape (n,)
            Calibrated, tared force, finite.
        sequence : array_like of int, shape (n,), optional
            Sequence numbers of the samples; by default they continue from the last one
            (0 for the first sample).

        Returns
        -------
        list of SegmentationEvent
        """
        values = np.atleast_1d(np.asarray(newtons, dtype=float))
        if values.ndim != 1:
            raise SegmentationError(f"force must be 1-D, got shape {values.shape}")
        if not np.all(np.isfinite(values)):
            raise SegmentationError("force contains NaN or infinity; drop those samples first")
        if sequence is None:
            start = 0 if self._next_sequence is None else self._next_sequence
            sequences = range(start, start + values.size)
        else:
            seq = np.atleast_1d(np.asarray(sequence))
            if seq.shape != values.shape or not np.issubdtype(seq.dtype, np.integer):
                raise SegmentationError(
                    f"sequence must be integers shaped like the force {values.shape}, "
                    f"got {seq.dtype} {seq.shape}"
                )
            sequences = seq.tolist()
        events: list[SegmentationEvent] = []
        for seq_no, value in zip(sequences, values.tolist(), strict=True):
            if self.complete:
                self.ignored_samples += 1
                continue
            expected = self._next_sequence
            if expected is not None and seq_no < expected:
                self.ignored_samples += 1
                continue
            gap = 0 if expected is None else seq_no - expected
            if gap > self._max_fill:
                events += self.finish()
                self._restart_detection()
            elif gap > 0:
                for k in range(1, gap + 1):
                    filled = self._last_value + (value - self._last_value) * k / (gap + 1)
                    self._step(seq_no - gap - 1 + k, filled, True, events)
                    if self.complete:
                        break
            if not self.complete:
                self._step(seq_no, value, False, events)
            self._next_sequence = seq_no + 1
            self._last_value = value
        return events

    def finish(self) -> list[SegmentationEvent]:
        """End the open incision, if any, with the samples it has (end of stream)."""
        if self._window is None:
            return []
        events: list[SegmentationEvent] = []
        self._close(events)
        return events

    def _step(self, seq: int, value: float, filled: bool, events: list[SegmentationEvent]) -> None:
        """Advance the detector by one sample."""
        self._recent.append(value)
        level = sum(self._recent) / len(self._recent)
        if self._window is None:
            self._rest_step(seq, value, level, filled, events)
        else:
            self._active_step(seq, value, level, filled, events)

    def _rest_step(
        self, seq: int, value: float, level: float, filled: bool, events: list[SegmentationEvent]
    ) -> None:
        """At rest: track the foot of a rise and confirm an onset."""
        s = self.settings
        self._history.append((seq, value, filled))
        self._foot = (seq if self._foot is None else self._foot) if level > s.end_n else None
        if level > s.onset_n:
            self._above += 1
            if self._above == 1:
                self._crossing = seq
        else:
            self._above = 0
        if self._above < self._onset_samples:
            return
        assert self._foot is not None and self._crossing is not None
        onset = max(self._foot, self._crossing - self._lead_samples) - self._pre_samples
        kept = [(q, v, f) for q, v, f in self._history if q >= onset]
        self._onset = kept[0][0]
        self._window = [v for _, v, _ in kept][: s.window_samples]
        self._filled = sum(f for _, _, f in kept[: s.window_samples])
        self._last_active = seq
        self._rest_run = 0
        number = len(self._incisions) + 1
        events.append(IncisionStarted(number, side_of(number), excision_of(number), self._onset))

    def _active_step(
        self, seq: int, value: float, level: float, filled: bool, events: list[SegmentationEvent]
    ) -> None:
        """In an incision: fill the window and confirm the end."""
        s = self.settings
        assert self._window is not None
        if len(self._window) < s.window_samples:
            self._window.append(value)
            self._filled += filled
        if abs(level) < s.end_n:
            self._rest_run += 1
        else:
            self._rest_run = 0
            self._last_active = seq
        if self._rest_run >= self._end_samples:
            self._close(events)

    def _close(self, events: list[SegmentationEvent]) -> None:
        """Emit the open incision (and the trial if it is the last) and return to rest."""
        s = self.settings
        assert self._window is not None
        profile = np.zeros(s.window_samples)
        profile[: len(self._window)] = self._window
        profile.setflags(write=False)
        number = len(self._incisions) + 1
        end = self._last_active
        if self._rest_run:  # the average stays above end_n for len(recent) - 1 samples
            end = max(self._onset, end - (self._recent.maxlen or 1) + 1)
        length = end - self._onset + 1
        incision = Incision(
            number=number,
            side=side_of(number),
            excision=excision_of(number),
            onset_sequence=self._onset,
            end_sequence=end,
            profile=profile,
            duration_s=length / s.sample_rate_hz,
            truncated=length > s.window_samples,
            filled_samples=int(self._filled),
        )
        self._incisions.append(incision)
        events.append(IncisionFinished(incision))
        if self.complete:
            events.append(TrialComplete(tuple(self._incisions)))
        self._window = None
        self._history.clear()
        self._foot = self._crossing = None
        self._above = 0


def segment_incisions(
    force_n: ArrayLike,
    settings: SegmenterSettings | None = None,
    sequence: ArrayLike | None = None,
) -> tuple[Incision, ...]:
    """Incisions of a whole recording (the online segmenter run once, then finished).

    Parameters
    ----------
    force_n : array_like, shape (n,)
        Tared force of one trial, newtons.
    settings : SegmenterSettings, optional
        Thresholds and durations.
    sequence : array_like of int, shape (n,), optional
        Sequence numbers; by default ``0 .. n-1``.

    Returns
    -------
    tuple of Incision
        In order, at most ``incisions_per_trial``; an incision still open at the end of the
        recording is included with the samples it has.
    """
    segmenter = IncisionSegmenter(settings)
    segmenter.push(force_n, sequence)
    segmenter.finish()
    return segmenter.incisions
