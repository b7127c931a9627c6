"""Tare at trial start and drift compensation between incisions.

The LDC1612 reading of the scalpel wanders slowly (temperature, the 3D-printed flexure
creeping), so a fixed zero from the load test does not hold over a trial. The compensator

1. tares: the first ``tare_s`` seconds of a trial must be quiet (no hand on the blade); their
   mean force becomes the baseline. While the window fills, samples are referred to the running
   mean, so output starts at once and the baseline is the window mean when it closes. A
   re-tare (:meth:`DriftCompensator.retare`) once a baseline exists keeps the output on the
   previous baseline while its window fills, and replaces it only if the window was quiet and
   not pressed (its mean at most ``max_tare_load_n`` above the previous baseline); otherwise
   the previous baseline stays and a ``tare`` warning says why, so a tare taken mid-cut never
   zeroes a load;
2. tracks drift: whenever the compensated force, averaged over ``smoothing_s`` against rest
   noise, has stayed within ``rest_threshold_n`` of zero for ``rest_hold_s``, the baseline
   follows the raw force by a first-order low-pass filter with time constant
   ``time_constant_s``, ``b <- b + (1 - exp(-dt / tau)) (f_raw - b)``; during an incision
   (and the hold time after it) the baseline is frozen. With the defaults and 4 s cuts every
   9 s, a drift of up to 0.015 N/s is followed (error at most 0.16 N over 20 noisy runs); a
   faster one leaves the rest band between cuts, is no longer followed, and the ``no_rest``
   warning says so. Slower filters lose the rest band sooner: the baseline lags behind;
3. warns (each condition once per excursion, also logged): a tare window that was not quiet,
   a baseline that drifted more than ``max_drift_n`` from the tare (re-armed below 80 % of
   it), a force that has not come back to rest for ``max_active_s``, and saturation: a force
   beyond ``force_limit_n``, differential counts within ``saturation_margin`` of the LDC1612
   28-bit range, or raw channel codes within that margin of 0 or the 28-bit maximum.

:class:`DriftCompensator` is the streaming form (push chunks of counts, get newtons back);
:func:`compensate_drift` runs it over a whole array.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from forceskill.instrument.calibration import Calibration

logger = logging.getLogger(__name__)

LDC1612_MAX_CODE = 2**28 - 1
"""Largest conversion result of an LDC1612 channel (28-bit data)."""

WarningKind = Literal["tare", "drift", "no_rest", "saturation"]


class DriftError(ValueError):
    """Invalid compensator settings or input samples, with the reason."""


@dataclass(frozen=True)
class InstrumentWarning:
    """A condition worth telling the trainee or instructor about, at one sample."""

    kind: WarningKind
    sample_index: int  # position in the stream since the compensator started (0-based)
    value: float  # the offending quantity: N for tare/drift/force, counts for codes
    message: str


@dataclass(frozen=True)
class DriftSettings:
    """Parameters of tare and drift tracking; times in seconds, forces in newtons.

    The defaults suit the thesis' unit (rest noise a few hundredths of a newton, incisions of
    0.5-5 N at 30 Hz): the rest band matches the segmenter's end threshold; a 1 s time
    constant after 0.5 s of rest re-zeroes within the 1-5 s pauses between incisions. A
    pause within an incision that
    is truly at rest is tracked too, which is harmless: the force there is zero.
    """

    sample_rate_hz: float = 30.0
    tare_s: float = 1.0
    quiet_std_n: float = 0.1
    rest_threshold_n: float = 0.15
    rest_hold_s: float = 0.5
    time_constant_s: float = 1.0
    max_drift_n: float = 0.5
    max_tare_load_n: float = 1.0
    max_active_s: float = 30.0
    force_limit_n: float = 15.0
    saturation_margin: float = 0.01
    smoothing_s: float = 0.1

    def __post_init__(self) -> None:
        positive = {
            "sample_rate_hz": self.sample_rate_hz,
            "tare_s": self.tare_s,
            "quiet_std_n": self.quiet_std_n,
            "rest_threshold_n": self.rest_threshold_n,
            "time_constant_s": self.time_constant_s,
            "max_drift_n": self.max_drift_n,
            "max_tare_load_n": self.max_tare_load_n,
            "max_active_s": self.max_active_s,
            "force_limit_n": self.force_limit_n,
        }
        for name, value in positive.items():
            if not math.isfinite(value) or value <= 0:
                raise DriftError(f"{name} must be a positive number, got {value!r}")
        for name in ("rest_hold_s", "smoothing_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise DriftError(f"{name} must be >= 0 seconds, got {value!r}")
        if not 0 <= self.saturation_margin < 0.5:
            raise DriftError(f"saturation_margin must be in [0, 0.5), got {self.saturation_margin}")

    @property
    def tare_samples(self) -> int:
        """Samples in the tare window (at least 1)."""
        return max(1, round(self.tare_s * self.sample_rate_hz))

    @property
    def hold_samples(self) -> int:
        """Consecutive rest samples before the baseline may move."""
        return round(self.rest_hold_s * self.sample_rate_hz)

    @property
    def smoothing_samples(self) -> int:
        """Samples averaged for the rest decision (at least 1)."""
        return max(1, round(self.smoothing_s * self.sample_rate_hz))

    @property
    def smoothing(self) -> float:
        """Per-sample gain of the baseline filter, ``1 - exp(-dt / tau)``."""
        return 1.0 - math.exp(-1.0 / (self.sample_rate_hz * self.time_constant_s))


@dataclass(frozen=True)
class CompensatedChunk:
    """Output of the compensator for one pushed chunk.

    Attributes
    ----------
    newtons : ndarray, shape (n,)
        Tared, drift-compensated force.
    baseline_n : ndarray, shape (n,)
        Baseline subtracted from each sample (raw calibrated force at rest).
    warnings : tuple of InstrumentWarning
        Conditions that started within the chunk.
    """

    newtons: NDArray[np.float64] = field(repr=False)
    baseline_n: NDArray[np.float64] = field(repr=False)
    warnings: tuple[InstrumentWarning, ...]


class DriftCompensator:
    """Streaming tare and drift compensation of calibrated counts (see the module docstring).

    Parameters
    ----------
    calibration : Calibration
        Converts counts to raw newtons before taring.
    settings : DriftSettings
        Tare window, rest band, filter time constant and warning limits.
    """

    def __init__(self, calibration: Calibration, settings: DriftSettings | None = None) -> None:
        self.calibration = calibration
        self.settings = settings or DriftSettings()
        self._index = 0
        self._tare_start = 0
        self._tare_sum = 0.0
        self._tare_sq = 0.0
        self._baseline = 0.0
        self._tare_n: float | None = None
        self._retaring = False
        self._rest_run = 0
        self._recent: deque[float] = deque(maxlen=self.settings.smoothing_samples)
        self._active_run = 0
        self._active: set[WarningKind] = set()

    @property
    def tare_n(self) -> float | None:
        """Baseline fixed by the tare window, or None while the window is still filling."""
        return self._tare_n

    @property
    def baseline_n(self) -> float:
        """Current baseline (raw calibrated force taken as zero)."""
        return self._baseline

    @property
    def drift_n(self) -> float:
        """How far the baseline has moved since the tare (0 before the tare completes)."""
        return 0.0 if self._tare_n is None else self._baseline - self._tare_n

    @property
    def taring(self) -> bool:
        """Whether a tare window is filling (the first one, or a re-tare's)."""
        return self._tare_n is None or self._retaring

    def retare(self) -> None:
        """Start a new tare window with the next sample; the baseline so far, if any, holds
        until the window closes quiet and unloaded (see the module docstring)."""
        self._tare_sum = self._tare_sq = 0.0
        self._tare_start = self._index
        self._retaring = self._tare_n is not None
        self._rest_run = self._active_run = 0
        self._recent.clear()

    def push(self, counts: ArrayLike, channel_codes: ArrayLike | None = None) -> CompensatedChunk:
        """Compensate a chunk of differential counts.

        Parameters
        ----------
        counts : array_like, shape (n,)
            Differential counts (active minus reference coil), finite.
        channel_codes : array_like, shape (n,) or (n, n_channels), optional
            Raw per-channel LDC1612 codes of the same samples, checked for saturation.

        Returns
        -------
        CompensatedChunk
            Force, baseline and the warnings raised by this chunk.
        """
        values = np.atleast_1d(np.asarray(counts, dtype=float))
        if values.ndim != 1:
            raise DriftError(f"counts must be 1-D, got shape {values.shape}")
        if not np.all(np.isfinite(values)):
            raise DriftError("counts contain NaN or infinity; drop those samples before pushing")
        codes = None
        if channel_codes is not None:
            codes = np.asarray(channel_codes, dtype=float).reshape(values.size, -1)
        raw = self.calibration.counts_to_newtons(values)
        out = np.empty_like(raw)
        base = np.empty_like(raw)
        warnings: list[InstrumentWarning] = []
        s = self.settings
        count_limit = LDC1612_MAX_CODE * (1 - s.saturation_margin)
        code_margin = LDC1612_MAX_CODE * s.saturation_margin
        for i, (f_raw, c) in enumerate(zip(raw.tolist(), values.tolist(), strict=True)):
            index = self._index
            self._index += 1
            if self._tare_n is None:
                self._tare_step(f_raw, index, warnings)
            force = f_raw - self._baseline
            base[i] = self._baseline
            out[i] = force
            if self._retaring:
                self._retare_step(f_raw, index, warnings)
            elif self._tare_n is not None:
                self._track(f_raw, force, index, warnings)
            over_force = abs(force) > s.force_limit_n
            saturated = over_force or abs(c) >= count_limit
            value = force if over_force else c
            if codes is not None:
                row = codes[i]
                bad = (row <= code_margin) | (row >= LDC1612_MAX_CODE - code_margin)
                if bad.any():
                    saturated, value = True, float(row[bad][0])
            self._flag(
                "saturation",
                saturated,
                index,
                value,
                f"sensor saturated at sample {index} ({value:.4g}): force beyond "
                f"{s.force_limit_n} N or counts at the LDC1612 range limit",
                warnings,
            )
        return CompensatedChunk(out, base, tuple(warnings))

    def _tare_step(self, f_raw: float, index: int, warnings: list[InstrumentWarning]) -> None:
        """Add a sample to the tare window; close it and check quietness when full."""
        n = index - self._tare_start + 1
        self._tare_sum += f_raw
        self._tare_sq += f_raw * f_raw
        self._baseline = self._tare_sum / n
        if n < self.settings.tare_samples:
            return
        self._tare_n = self._baseline
        spread = math.sqrt(max(self._tare_sq / n - self._baseline**2, 0.0))
        if spread > self.settings.quiet_std_n:
            self._emit(
                "tare",
                index,
                spread,
                f"tare window was not quiet (std {spread:.3g} N > {self.settings.quiet_std_n} N):"
                " keep the blade untouched at trial start and tare again",
                warnings,
            )

    def _retare_step(self, f_raw: float, index: int, warnings: list[InstrumentWarning]) -> None:
        """Add a sample to a re-tare window; when full, apply its mean only if quiet and
        unloaded, else keep the previous baseline and say why."""
        s = self.settings
        n = index - self._tare_start + 1
        self._tare_sum += f_raw
        self._tare_sq += f_raw * f_raw
        if n < s.tare_samples:
            return
        self._retaring = False
        mean = self._tare_sum / n
        spread = math.sqrt(max(self._tare_sq / n - mean**2, 0.0))
        load = mean - self._baseline
        if spread > s.quiet_std_n or load > s.max_tare_load_n:
            self._emit(
                "tare",
                index,
                spread if spread > s.quiet_std_n else load,
                f"tare not applied: the force moved (std {spread:.3g} N, limit {s.quiet_std_n} N)"
                f" or pressed the blade ({load:+.3g} N, limit {s.max_tare_load_n} N) while it "
                "was taken; the previous zero is kept: lift the blade and tare again",
                warnings,
            )
            return
        self._baseline = self._tare_n = mean
        self._active -= {"drift", "no_rest"}

    def _track(
        self, f_raw: float, force: float, index: int, warnings: list[InstrumentWarning]
    ) -> None:
        """Move the baseline towards the raw force after a long enough rest."""
        s = self.settings
        self._recent.append(force)
        level = sum(self._recent) / len(self._recent)
        self._rest_run = self._rest_run + 1 if abs(level) < s.rest_threshold_n else 0
        if self._rest_run > s.hold_samples:
            self._baseline += s.smoothing * (f_raw - self._baseline)
        drift = self.drift_n
        if abs(drift) > s.max_drift_n or abs(drift) <= 0.8 * s.max_drift_n:
            self._flag(
                "drift",
                abs(drift) > s.max_drift_n,
                index,
                drift,
                f"baseline drifted {drift:+.3g} N since the tare (limit {s.max_drift_n} N): "
                "check the blade and tare before the next trial",
                warnings,
            )
        self._active_run = 0 if self._rest_run else self._active_run + 1
        self._flag(
            "no_rest",
            self._active_run > s.max_active_s * s.sample_rate_hz,
            index,
            force,
            f"force has not returned to rest for {s.max_active_s} s (now {force:.3g} N): "
            "fast drift or a hand on the blade; lift the blade and tare again",
            warnings,
        )

    def _flag(
        self,
        kind: WarningKind,
        condition: bool,
        index: int,
        value: float,
        message: str,
        warnings: list[InstrumentWarning],
    ) -> None:
        """Warn when ``condition`` becomes true; re-arm once it is false again."""
        if not condition:
            self._active.discard(kind)
        elif kind not in self._active:
            self._active.add(kind)
            self._emit(kind, index, value, message, warnings)

    @staticmethod
    def _emit(
        kind: WarningKind,
        index: int,
        value: float,
        message: str,
        warnings: list[InstrumentWarning],
    ) -> None:
        logger.warning(message)
        warnings.append(InstrumentWarning(kind, index, float(value), message))


def compensate_drift(
    counts: ArrayLike,
    calibration: Calibration,
    settings: DriftSettings | None = None,
    channel_codes: ArrayLike | None = None,
) -> CompensatedChunk:
    """Tare and drift-compensate a whole recording (the streaming form applied once).

    Parameters
    ----------
    counts : array_like, shape (n,)
        Differential counts of one trial, from its start (the tare window comes first).
    calibration : Calibration
        Counts -> newtons.
    settings : DriftSettings, optional
        Defaults as :class:`DriftSettings`.
    channel_codes : array_like, shape (n,) or (n, n_channels), optional
        Raw channel codes for the saturation check.

    Returns
    -------
    CompensatedChunk
        Force in newtons, the baseline and every warning of the recording.
    """
    return DriftCompensator(calibration, settings).push(counts, channel_codes)
