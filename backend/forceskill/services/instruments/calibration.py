"""The load-test use case: plan it, record its readings, fit the calibration, store and audit it.

An operator loads the scalpel's blade with known masses (ascending, then descending), takes
repeated readings at each step and the fit of ``counts = sensitivity * load + offset`` becomes
the instrument's newest calibration (thesis section 5.2). The numerics live in
:mod:`forceskill.instrument.calibration`; this module validates against the plan, stores the
fit with its full report and every reading in ``Calibration.load_test`` and writes the audit row.
Demo sites have no scalpel attached, so readings may also come from
:func:`~forceskill.instrument.calibration.simulate_load_test`; such calibrations are marked
``source="simulated"`` everywhere they are shown.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from sqlalchemy.orm import Session

from forceskill.instrument.calibration import (
    NOMINAL_SENSITIVITY,
    THESIS_MASSES_KG,
    Calibration,
    CalibrationError,
    LoadStep,
    LoadTest,
    LoadTestRecorder,
    PlannedStep,
    fit_calibration,
    plan_load_test,
    simulate_load_test,
)
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal
from forceskill.services.errors import Conflict, InvalidInput, NotFound
from forceskill.services.instruments import instruments
from forceskill.storage.models import Calibration as CalibrationRow

LOAD_TEST_FORMAT = 1
"""Version of the layout stored in ``Calibration.load_test``."""

Source = Literal["operator", "simulated"]


@dataclass(frozen=True)
class LoadTestPlan:
    """What the operator is asked to do, and the settings that produced it."""

    masses_kg: tuple[float, ...]
    readings_per_step: int
    unload: bool
    steps: tuple[PlannedStep, ...]


@dataclass(frozen=True)
class StepReadings:
    """The readings an operator took at one step of the plan (counts, in reading order)."""

    mass_kg: float
    direction: Literal["loading", "unloading"]
    readings: tuple[float, ...]


@dataclass(frozen=True)
class StoredLoadTest:
    """A stored calibration with its load test rebuilt as domain objects (for figures)."""

    row: CalibrationRow
    test: LoadTest
    calibration: Calibration
    source: Source


def plan(
    masses_kg: Sequence[float] = THESIS_MASSES_KG,
    readings_per_step: int = 10,
    unload: bool = True,
) -> LoadTestPlan:
    """The ordered steps of a load test (loading ascending, unloading descending).

    Raises
    ------
    InvalidInput
        Fewer than 2 distinct masses, a negative mass, or fewer than 2 readings per step.
    """
    try:
        steps = plan_load_test(masses_kg, readings_per_step, unload)
    except CalibrationError as exc:
        raise InvalidInput(str(exc)) from exc
    masses = tuple(sorted({float(m) for m in masses_kg}))
    return LoadTestPlan(masses, readings_per_step, unload, steps)


def record(test_plan: LoadTestPlan, steps: Sequence[StepReadings]) -> LoadTest:
    """Feed the operator's readings to a recorder in plan order and return the load test.

    Each submitted step must be the plan's next step (same mass and direction) and hold exactly
    the readings the plan asks for, so a mislabelled or short step is refused instead of being
    silently merged into its neighbour.
    """
    recorder = LoadTestRecorder(test_plan.steps)
    for number, step in enumerate(steps, start=1):
        expected = recorder.current
        if expected is None:
            raise InvalidInput(
                f"step {number} is beyond the plan: it has {len(test_plan.steps)} steps"
            )
        if not np.isclose(step.mass_kg, expected.mass_kg) or step.direction != expected.direction:
            raise InvalidInput(
                f"step {number} should be {expected.mass_kg:g} kg {expected.direction}, "
                f"got {step.mass_kg:g} kg {step.direction}",
                details={"step": number},
            )
        if len(step.readings) != expected.readings_needed:
            raise InvalidInput(
                f"step {number} ({expected.mass_kg:g} kg {expected.direction}) needs "
                f"{expected.readings_needed} readings, got {len(step.readings)}",
                details={"step": number},
            )
        try:
            recorder.record(np.asarray(step.readings, dtype=float))
        except CalibrationError as exc:
            raise InvalidInput(f"step {number}: {exc}", details={"step": number}) from exc
    if not recorder.complete:
        raise InvalidInput(
            f"the load test is incomplete: {len(steps)} of {len(test_plan.steps)} steps recorded"
        )
    return recorder.load_test()


def simulated_readings(test_plan: LoadTestPlan, seed: int = 0) -> tuple[StepReadings, ...]:
    """Readings of a simulated unit with the thesis' characteristics, one set per planned step.

    The simulated unit has the thesis' sensitivity (3,752 counts/N), 1.4 % non-linearity,
    3.9 % hysteresis and 0.58 % spread (all % FS), so a fit of these readings should recover
    numbers close to those.
    """
    try:
        test = simulate_load_test(
            sensitivity=NOMINAL_SENSITIVITY,
            masses=test_plan.masses_kg,
            seed=seed,
            readings_per_step=test_plan.readings_per_step,
        )
    except CalibrationError as exc:
        raise InvalidInput(str(exc)) from exc
    planned = {(p.mass_kg, p.direction) for p in test_plan.steps}
    return tuple(
        StepReadings(s.mass_kg, s.direction, tuple(float(r) for r in s.readings))
        for s in test.steps
        if (s.mass_kg, s.direction) in planned
    )


def _load_test_document(
    test_plan: LoadTestPlan, test: LoadTest, fitted: Calibration, source: Source, note: str
) -> dict[str, Any]:
    """The JSON stored with the calibration: plan, every reading and the fitted report."""
    return {
        "format": LOAD_TEST_FORMAT,
        "source": source,
        "note": note,
        "plan": {
            "masses_kg": list(test_plan.masses_kg),
            "readings_per_step": test_plan.readings_per_step,
            "unload": test_plan.unload,
        },
        "steps": [
            {
                "mass_kg": s.mass_kg,
                "direction": s.direction,
                "load_n": s.load_n,
                "readings": s.readings.tolist(),
            }
            for s in test.steps
        ],
        "calibration": fitted.to_dict(),
    }


def run_load_test(
    session: Session,
    principal: Principal,
    instrument_id: int,
    *,
    test_plan: LoadTestPlan,
    steps: Sequence[StepReadings],
    source: Source = "operator",
    note: str = "",
) -> StoredLoadTest:
    """Record, fit and store a load test as the instrument's newest calibration.

    Nothing is stored unless every step matches the plan and the fit succeeds.

    Raises
    ------
    InvalidInput
        Steps out of plan order, a wrong number of readings, or readings that do not change
        with load (sensitivity zero).
    NotFound, Forbidden
        Unknown instrument, or a caller who may not calibrate instruments.
    """
    instrument = instruments.get_instrument(session, principal, instrument_id)
    test = record(test_plan, steps)
    try:
        fitted = fit_calibration(test)
    except CalibrationError as exc:
        raise InvalidInput(str(exc)) from exc
    report = fitted.report
    assert report is not None  # fit_calibration always characterises the unit
    row = instruments.add_calibration(
        session,
        principal,
        instrument.id,
        sensitivity_counts_per_n=fitted.sensitivity_counts_per_n,
        offset_counts=fitted.offset_counts,
        nonlinearity_pct_fs=report.nonlinearity_pct_fs,
        hysteresis_pct_fs=report.hysteresis_pct_fs,
        accuracy_pct_fs=report.accuracy_pct_fs,
        full_scale_n=report.full_scale_n,
        load_test=_load_test_document(test_plan, test, fitted, source, note),
    )
    audit.record(
        session,
        principal.user,
        "load_test",
        "calibration",
        row.id,
        instrument=instrument.serial,
        source=source,
        steps=len(test.steps),
        readings=report.n_readings,
    )
    return StoredLoadTest(row=row, test=test, calibration=fitted, source=source)


def stored_load_test(
    session: Session, principal: Principal, instrument_id: int, calibration_id: int
) -> StoredLoadTest:
    """A stored calibration of this instrument with its load test, or NotFound.

    A calibration entered by hand (no readings stored) exists, so it is a Conflict, with that
    reason: 404 names only a missing row.
    """
    instrument = instruments.get_instrument(session, principal, instrument_id)
    row = session.get(CalibrationRow, calibration_id)
    if row is None or row.instrument_id != instrument.id:
        raise NotFound(
            f"instrument {instrument.serial} has no calibration with id {calibration_id}"
        )
    document = row.load_test or {}
    if document.get("format") != LOAD_TEST_FORMAT:
        raise Conflict(
            f"calibration {calibration_id} was entered without a load test; there are no "
            "readings to show"
        )
    try:
        test = LoadTest(
            tuple(
                LoadStep(float(s["mass_kg"]), s["direction"], np.asarray(s["readings"], float))
                for s in document["steps"]
            )
        )
        fitted = Calibration.from_dict(document["calibration"])
    except (KeyError, TypeError, CalibrationError) as exc:
        raise InvalidInput(
            f"calibration {calibration_id} holds a damaged load test: {exc}"
        ) from exc
    return StoredLoadTest(row=row, test=test, calibration=fitted, source=document["source"])


def report_of(row: CalibrationRow) -> dict[str, Any] | None:
    """The stored fit report of a calibration (None when it was entered by hand)."""
    document = row.load_test or {}
    if document.get("format") != LOAD_TEST_FORMAT:
        return None
    return document["calibration"]["report"]


def source_of(row: CalibrationRow) -> Source | Literal["manual"]:
    """Where a calibration's numbers came from: an operator's load test, a simulation, or typed."""
    document = row.load_test or {}
    if document.get("format") != LOAD_TEST_FORMAT:
        return "manual"
    return document["source"]
