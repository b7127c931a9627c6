"""Load-test calibration of the sensorised scalpel: counts <-> newtons (thesis section 5.2).

The characterised unit was loaded with ten 100 g weights (0.98-9.8 N), readings taken while
loading and again while unloading, N = 10 readings per step. The thesis reports a linear
least-squares fit to the loading curve (3,752 counts per newton), non-linearity 1.4 %,
hysteresis 3.9 % and accuracy 0.58 %, all relative to full scale. This module reproduces that
workflow for any unit:

* :func:`plan_load_test` and :class:`LoadTestRecorder` walk an operator through the steps
  (loading in ascending mass, then unloading in descending mass) and collect readings;
* :func:`fit_calibration` fits ``counts = sensitivity * load + offset`` and characterises the
  unit (:class:`CalibrationReport`);
* :class:`Calibration` is the frozen, JSON-safe result that converts counts to newtons;
* :func:`simulate_load_test` generates a load test with known characteristics.

Definitions used throughout (``FSO`` = full-scale output = ``|sensitivity| * full_scale_n``,
the fitted output span from 0 N to the largest load):

* non-linearity: max over loading steps of ``|mean reading - fit(load)|`` / FSO;
* hysteresis: max over loads present in both directions of
  ``|mean unloading reading - mean loading reading|`` / FSO;
* accuracy: max over steps of the sample standard deviation (ddof=1) of the repeated readings
  / FSO (the thesis' "maximum standard deviation of sensor output relative to the maximum
  load"). The root-mean-square error of the fit, in newtons, is reported separately.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

STANDARD_GRAVITY = 9.80665
"""Standard acceleration of gravity in m/s^2 (kg -> N)."""

NOMINAL_SENSITIVITY = 3752.0
"""Sensitivity of the unit characterised in the thesis, counts per newton."""

THESIS_MASSES_KG = tuple(round(0.1 * k, 1) for k in range(1, 11))
"""Cumulative masses of the thesis load test: ten 100 g weights (0.98-9.8 N)."""

SENSITIVITY_MIN = 100.0
SENSITIVITY_MAX = 150_000.0
"""Physically plausible sensitivities of an LDC1612 scalpel, counts per newton.

The coil rests at 2.985 MHz (about 10,016,000 counts) and the flexure's whole 1.6 mm travel
moves it by 40 kHz, about 134,000 counts (thesis 5.2, firmware/PROTOCOL.md); the thesis unit
gives 3,752 counts/N. Above 150,000 counts/N the whole travel would be used up by less than
1 N, below the 1.5-3.5 N peaks of a normal cut, so such a unit cannot record an incision.
Below 100 counts/N the travel would span over 1,300 N (no hand-held scalpel flexure is built
for that) and the LDC's 14-15 effective bits over the travel (4-8 counts) would resolve only
0.04-0.08 N. The sign is positive: force moves the target towards the active coil, raising
``active - reference``.
"""

OFFSET_LIMIT = float(2**28)
"""Largest magnitude of a calibration offset: the LDC1612's 28-bit code range."""

CALIBRATION_FORMAT = 1
"""Version of the dictionary layout written by :meth:`Calibration.to_dict`."""

Direction = Literal["loading", "unloading"]
_DIRECTIONS: tuple[Direction, ...] = ("loading", "unloading")


class CalibrationError(ValueError):
    """A load test or a stored calibration that cannot be used, with the reason."""


def check_plausible(sensitivity_counts_per_n: float, offset_counts: float) -> None:
    """Refuse a calibration outside :data:`SENSITIVITY_MIN`..:data:`SENSITIVITY_MAX` counts/N.

    Raises
    ------
    CalibrationError
        Non-finite numbers, a sensitivity outside the plausible range, or an offset beyond
        the 28-bit code range.
    """
    s, offset = sensitivity_counts_per_n, offset_counts
    if not (math.isfinite(s) and SENSITIVITY_MIN <= s <= SENSITIVITY_MAX):
        raise CalibrationError(
            f"sensitivity {s!r} counts/N is not plausible for this scalpel: it must be "
            f"between {SENSITIVITY_MIN:g} and {SENSITIVITY_MAX:g} counts/N "
            f"(the thesis unit: {NOMINAL_SENSITIVITY:g})"
        )
    if not (math.isfinite(offset) and abs(offset) < OFFSET_LIMIT):
        raise CalibrationError(f"offset {offset!r} counts must be finite and below 2^28")


@dataclass(frozen=True, eq=False)
class LoadStep:
    """Repeated readings of the instrument with one known mass on the blade.

    Attributes
    ----------
    mass_kg : float
        Total mass on the blade during this step, kilograms (0 allowed: the unloaded blade).
    direction : {"loading", "unloading"}
        Whether the step was reached by adding or by removing mass.
    readings : ndarray, shape (n_readings,)
        Differential counts read at this step; at least 2 (the spread gives the accuracy).
    """

    mass_kg: float
    direction: Direction
    readings: NDArray[np.float64] = field(repr=False)

    def __post_init__(self) -> None:
        if not math.isfinite(self.mass_kg) or self.mass_kg < 0:
            raise CalibrationError(f"mass must be a finite number >= 0 kg, got {self.mass_kg!r}")
        if self.direction not in _DIRECTIONS:
            raise CalibrationError(
                f"direction must be 'loading' or 'unloading', got {self.direction!r}"
            )
        readings = np.asarray(self.readings, dtype=float)
        if readings.ndim != 1 or readings.size < 2:
            raise CalibrationError(
                f"step {self.mass_kg} kg ({self.direction}) needs at least 2 repeated readings "
                f"in a 1-D array, got shape {readings.shape}"
            )
        if not np.all(np.isfinite(readings)):
            raise CalibrationError(
                f"step {self.mass_kg} kg ({self.direction}) has non-finite readings (NaN/inf)"
            )
        readings = readings.copy()
        readings.setflags(write=False)
        object.__setattr__(self, "readings", readings)

    @property
    def load_n(self) -> float:
        """Force of the mass under standard gravity, newtons."""
        return self.mass_kg * STANDARD_GRAVITY


@dataclass(frozen=True)
class LoadTest:
    """A complete load test: the steps in the order they were taken."""

    steps: tuple[LoadStep, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "steps", tuple(self.steps))
        if not self.loading:
            raise CalibrationError("a load test needs loading steps; none were recorded")

    @property
    def loading(self) -> tuple[LoadStep, ...]:
        """Steps taken while adding mass."""
        return tuple(s for s in self.steps if s.direction == "loading")

    @property
    def unloading(self) -> tuple[LoadStep, ...]:
        """Steps taken while removing mass."""
        return tuple(s for s in self.steps if s.direction == "unloading")


@dataclass(frozen=True)
class PlannedStep:
    """One step an operator is asked to perform: put ``mass_kg`` on the blade, read n times."""

    mass_kg: float
    direction: Direction
    readings_needed: int


def plan_load_test(
    masses_kg: Sequence[float] = THESIS_MASSES_KG,
    readings_per_step: int = 10,
    unload: bool = True,
) -> tuple[PlannedStep, ...]:
    """Order of a load test: masses ascending (loading), then descending (unloading).

    Parameters
    ----------
    masses_kg : sequence of float
        Cumulative masses on the blade, kilograms; at least 2 distinct values.
    readings_per_step : int
        Repeated readings at each step (the thesis used 10); at least 2.
    unload : bool
        Whether to plan the unloading half (needed for hysteresis).

    Returns
    -------
    tuple of PlannedStep
        ``len(masses)`` loading steps followed, if ``unload``, by the same masses in reverse
        (the largest mass is not repeated: the unloading curve starts where loading ended).
    """
    masses = sorted({float(m) for m in masses_kg})
    if len(masses) < 2:
        raise CalibrationError(f"a load test needs at least 2 distinct masses, got {masses_kg!r}")
    if masses[0] < 0 or not all(math.isfinite(m) for m in masses):
        raise CalibrationError(f"masses must be finite and >= 0 kg, got {masses_kg!r}")
    if readings_per_step < 2:
        raise CalibrationError(f"readings_per_step must be >= 2, got {readings_per_step}")
    plan = [PlannedStep(m, "loading", readings_per_step) for m in masses]
    if unload:
        plan += [PlannedStep(m, "unloading", readings_per_step) for m in reversed(masses[:-1])]
    return tuple(plan)


class LoadTestRecorder:
    """Collects readings for a planned load test, one step after the other.

    The caller shows :attr:`current` to the operator, feeds the counts read while that mass is
    on the blade to :meth:`record`, and calls :meth:`load_test` once :attr:`complete`.
    Readings beyond what a step needs are discarded (the operator is about to change masses).
    """

    def __init__(self, plan: Sequence[PlannedStep]) -> None:
        if not plan:
            raise CalibrationError("the load-test plan is empty")
        self._plan = tuple(plan)
        self._done: list[LoadStep] = []
        self._pending: list[float] = []

    @property
    def current(self) -> PlannedStep | None:
        """The step being recorded, or None when the test is complete."""
        return self._plan[len(self._done)] if not self.complete else None

    @property
    def complete(self) -> bool:
        """Whether every planned step has its readings."""
        return len(self._done) == len(self._plan)

    def record(self, counts: ArrayLike) -> int:
        """Add readings to the current step; returns how many the step still needs.

        Parameters
        ----------
        counts : array_like, shape (n,)
            Differential counts read with the current mass on the blade.
        """
        step = self.current
        if step is None:
            raise CalibrationError("the load test is already complete")
        values = np.atleast_1d(np.asarray(counts, dtype=float))
        if values.ndim != 1 or not np.all(np.isfinite(values)):
            raise CalibrationError("readings must be a 1-D array of finite counts")
        self._pending.extend(values[: step.readings_needed - len(self._pending)].tolist())
        if len(self._pending) < step.readings_needed:
            return step.readings_needed - len(self._pending)
        self._done.append(LoadStep(step.mass_kg, step.direction, np.array(self._pending)))
        self._pending = []
        return 0

    def load_test(self) -> LoadTest:
        """The recorded load test; only once every step is recorded."""
        if not self.complete:
            raise CalibrationError(
                f"load test incomplete: {len(self._done)} of {len(self._plan)} steps recorded"
            )
        return LoadTest(tuple(self._done))


@dataclass(frozen=True)
class CalibrationReport:
    """Characterisation of a unit from its load test (definitions in the module docstring).

    Attributes
    ----------
    full_scale_n : float
        Largest load of the test, newtons.
    nonlinearity_pct_fs, hysteresis_pct_fs, accuracy_pct_fs : float
        Percent of full-scale output; hysteresis is None when the test had no unloading.
    rms_error_n : float
        Root-mean-square error of the fit over all loading readings, newtons.
    loads_n : tuple of float, length n_loading_steps
        Loads of the loading steps, ascending.
    residuals_counts : tuple of float, length n_loading_steps
        Mean loading reading minus the fitted line at each of ``loads_n``.
    n_readings : int
        Readings used, both directions.
    """

    full_scale_n: float
    nonlinearity_pct_fs: float
    hysteresis_pct_fs: float | None
    accuracy_pct_fs: float
    rms_error_n: float
    loads_n: tuple[float, ...]
    residuals_counts: tuple[float, ...]
    n_readings: int


@dataclass(frozen=True)
class Calibration:
    """Linear map between differential counts and force: ``counts = s * newtons + offset``.

    Attributes
    ----------
    sensitivity_counts_per_n : float
        Slope ``s``, counts per newton; non-zero, either sign.
    offset_counts : float
        Counts at zero load during the load test (the trial's tare replaces it at run time).
    report : CalibrationReport or None
        The load-test characterisation; None for a nominal calibration.
    """

    sensitivity_counts_per_n: float
    offset_counts: float
    report: CalibrationReport | None = None

    def __post_init__(self) -> None:
        s = self.sensitivity_counts_per_n
        if not math.isfinite(s) or s == 0:
            raise CalibrationError(f"sensitivity must be finite and non-zero, got {s!r}")
        if not math.isfinite(self.offset_counts):
            raise CalibrationError(f"offset must be finite, got {self.offset_counts!r}")

    @classmethod
    def nominal(
        cls, sensitivity_counts_per_n: float = NOMINAL_SENSITIVITY, offset_counts: float = 0.0
    ) -> Calibration:
        """A calibration without a load test (defaults: the unit characterised in the thesis)."""
        return cls(float(sensitivity_counts_per_n), float(offset_counts))

    def counts_to_newtons(self, counts: ArrayLike) -> NDArray[np.float64]:
        """Force for differential counts, newtons; same shape as ``counts``."""
        return (np.asarray(counts, dtype=float) - self.offset_counts) / (
            self.sensitivity_counts_per_n
        )

    def newtons_to_counts(self, newtons: ArrayLike) -> NDArray[np.float64]:
        """Differential counts for a force in newtons; same shape as ``newtons``."""
        return np.asarray(newtons, dtype=float) * self.sensitivity_counts_per_n + (
            self.offset_counts
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dictionary (plain floats, ints, lists, None) for storage."""
        report = None
        if self.report is not None:
            report = asdict(self.report)
            report["loads_n"] = list(self.report.loads_n)
            report["residuals_counts"] = list(self.report.residuals_counts)
        return {
            "format": CALIBRATION_FORMAT,
            "sensitivity_counts_per_n": float(self.sensitivity_counts_per_n),
            "offset_counts": float(self.offset_counts),
            "report": report,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Calibration:
        """Inverse of :meth:`to_dict`; raises CalibrationError on a malformed dictionary."""
        if data.get("format") != CALIBRATION_FORMAT:
            raise CalibrationError(
                f"unsupported calibration format {data.get('format')!r}, "
                f"expected {CALIBRATION_FORMAT}"
            )
        try:
            raw = data["report"]
            report = None
            if raw is not None:
                report = CalibrationReport(
                    full_scale_n=float(raw["full_scale_n"]),
                    nonlinearity_pct_fs=float(raw["nonlinearity_pct_fs"]),
                    hysteresis_pct_fs=(
                        None
                        if raw["hysteresis_pct_fs"] is None
                        else float(raw["hysteresis_pct_fs"])
                    ),
                    accuracy_pct_fs=float(raw["accuracy_pct_fs"]),
                    rms_error_n=float(raw["rms_error_n"]),
                    loads_n=tuple(float(v) for v in raw["loads_n"]),
                    residuals_counts=tuple(float(v) for v in raw["residuals_counts"]),
                    n_readings=int(raw["n_readings"]),
                )
            return cls(
                float(data["sensitivity_counts_per_n"]), float(data["offset_counts"]), report
            )
        except CalibrationError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"malformed calibration dictionary: {exc!r}") from exc


def _step_means(steps: Sequence[LoadStep]) -> dict[float, float]:
    """Mean reading per distinct mass (steps repeated at one mass are pooled)."""
    pooled: dict[float, list[float]] = {}
    for step in steps:
        pooled.setdefault(step.mass_kg, []).extend(step.readings.tolist())
    return {mass: float(np.mean(values)) for mass, values in sorted(pooled.items())}


def fit_calibration(test: LoadTest, require_hysteresis: bool = False) -> Calibration:
    """Least-squares line through the loading readings and the unit's characterisation.

    Parameters
    ----------
    test : LoadTest
        Loading steps with at least 2 distinct masses; unloading steps for hysteresis.
    require_hysteresis : bool
        Raise instead of reporting ``hysteresis_pct_fs=None`` when no load was read in both
        directions.

    Returns
    -------
    Calibration
        Sensitivity and offset of ``counts = s * load_n + offset`` fitted to every loading
        reading (as the thesis fits the loading curve), with its :class:`CalibrationReport`.
    """
    loading = test.loading
    loads = np.concatenate([np.full(s.readings.size, s.load_n) for s in loading])
    counts = np.concatenate([s.readings for s in loading])
    if np.unique(loads).size < 2:
        raise CalibrationError(
            "loading steps need at least 2 distinct masses to fit a line, got "
            f"{sorted({s.mass_kg for s in loading})} kg"
        )
    design = np.column_stack([loads, np.ones_like(loads)])
    (sensitivity, offset), *_ = np.linalg.lstsq(design, counts, rcond=None)
    full_scale_n = float(loads.max())
    fso = abs(sensitivity) * full_scale_n
    spread = max(float(np.std(s.readings, ddof=1)) for s in test.steps)
    if fso <= max(spread, 1e-9 * float(np.max(np.abs(counts)))):
        raise CalibrationError(
            f"the readings change by {fso:.3g} counts over the load range, no more than their "
            f"spread ({spread:.3g} counts): sensitivity is zero; is the blade loaded?"
        )

    loading_means = _step_means(loading)
    masses = np.array(list(loading_means))
    residuals = np.array(list(loading_means.values())) - (
        sensitivity * masses * STANDARD_GRAVITY + offset
    )
    unloading_means = _step_means(test.unloading)
    common = sorted(set(loading_means) & set(unloading_means))
    if common:
        hysteresis = max(abs(unloading_means[m] - loading_means[m]) for m in common) / fso * 100
    elif require_hysteresis:
        raise CalibrationError(
            "hysteresis needs unloading readings at masses also read while loading; "
            f"unloading masses {sorted(unloading_means)} kg share none with loading"
        )
    else:
        hysteresis = None
    rms_error_n = float(np.sqrt(np.mean((counts - design @ [sensitivity, offset]) ** 2)))
    report = CalibrationReport(
        full_scale_n=full_scale_n,
        nonlinearity_pct_fs=float(np.max(np.abs(residuals)) / fso * 100),
        hysteresis_pct_fs=None if hysteresis is None else float(hysteresis),
        accuracy_pct_fs=spread / fso * 100,
        rms_error_n=rms_error_n / abs(float(sensitivity)),
        loads_n=tuple(float(m * STANDARD_GRAVITY) for m in masses),
        residuals_counts=tuple(float(r) for r in residuals),
        n_readings=sum(s.readings.size for s in test.steps),
    )
    return Calibration(float(sensitivity), float(offset), report)


def simulate_load_test(
    sensitivity: float = NOMINAL_SENSITIVITY,
    offset: float = 0.0,
    masses: Sequence[float] = THESIS_MASSES_KG,
    noise: float = 0.0058,
    hysteresis: float = 0.039,
    nonlinearity: float = 0.014,
    seed: int = 0,
    readings_per_step: int = 10,
) -> LoadTest:
    """A load test of a simulated unit with known characteristics, in the planned order.

    Parameters
    ----------
    sensitivity, offset : float
        True line ``counts = sensitivity * load_n + offset`` (counts/N, counts).
    masses : sequence of float
        Cumulative masses, kilograms (default: the thesis' ten 100 g steps).
    noise : float
        Standard deviation of each reading, as a fraction of full-scale output.
    hysteresis : float
        Largest unloading-minus-loading difference, fraction of FSO; the difference follows
        ``x (1 - x)`` in the relative load ``x`` (zero at both ends of the range).
    nonlinearity : float
        Largest deviation of the loading curve from its least-squares line, fraction of FSO; a
        quadratic bow made orthogonal to the line so the true sensitivity stays the best fit.
    seed : int
        Seed of the noise generator.
    readings_per_step : int
        Repeated readings per step.

    Returns
    -------
    LoadTest
        The steps of :func:`plan_load_test` (loading ascending, then unloading descending).
    """
    for name, value in (
        ("noise", noise),
        ("hysteresis", hysteresis),
        ("nonlinearity", nonlinearity),
    ):
        if not math.isfinite(value) or value < 0:
            raise CalibrationError(f"{name} must be a finite fraction >= 0, got {value!r}")
    plan = plan_load_test(masses, readings_per_step)
    distinct = np.array(sorted({p.mass_kg for p in plan})) * STANDARD_GRAVITY
    full_scale_n = float(distinct.max())
    fso = abs(sensitivity) * full_scale_n
    x = distinct / full_scale_n
    bow = x**2 - np.polyval(np.polyfit(x, x**2, 1), x)
    if nonlinearity > 0 and np.max(np.abs(bow)) < 1e-12:
        raise CalibrationError("non-linearity needs at least 3 distinct masses to show")
    bow = bow / max(np.max(np.abs(bow)), 1e-12) * nonlinearity * fso
    lag = x * (1 - x)
    if hysteresis > 0 and np.max(lag) == 0:
        raise CalibrationError("hysteresis needs a mass between the smallest and the largest")
    lag = lag / max(np.max(lag), 1e-12) * hysteresis * fso * np.sign(sensitivity)
    rng = np.random.default_rng(seed)
    steps = []
    for planned in plan:
        k = int(np.argmin(np.abs(distinct - planned.mass_kg * STANDARD_GRAVITY)))
        mean = sensitivity * distinct[k] + offset + bow[k]
        if planned.direction == "unloading":
            mean += lag[k]
        readings = mean + rng.normal(0.0, noise * fso, planned.readings_needed)
        steps.append(LoadStep(planned.mass_kg, planned.direction, readings))
    return LoadTest(tuple(steps))
