"""Instruments, their calibrations and guided load tests."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.catalog import (
    CalibrationCreate,
    CalibrationRead,
    CalibrationReportRead,
    InstrumentCreate,
    InstrumentRead,
    InstrumentUpdate,
    LoadStepReadings,
    LoadTestCreate,
    LoadTestPlanRead,
    LoadTestRead,
    PlannedStepRead,
    SimulatedLoadTestRead,
)
from forceskill.instrument.calibration import STANDARD_GRAVITY, THESIS_MASSES_KG
from forceskill.services.instruments import calibration, instruments
from forceskill.views.calibration import load_test_figure

router = APIRouter(prefix="/instruments", tags=["instruments"])

MassesQuery = Annotated[
    list[float] | None,
    Query(
        min_length=2,
        max_length=50,
        description="Cumulative masses on the blade, kilograms (default: ten 100 g steps)",
    ),
]


def _plan_read(test_plan: calibration.LoadTestPlan) -> dict[str, Any]:
    return {
        "masses_kg": list(test_plan.masses_kg),
        "readings_per_step": test_plan.readings_per_step,
        "unload": test_plan.unload,
        "steps": [
            PlannedStepRead(
                number=k,
                mass_kg=s.mass_kg,
                load_n=s.mass_kg * STANDARD_GRAVITY,
                direction=s.direction,
                readings_needed=s.readings_needed,
            )
            for k, s in enumerate(test_plan.steps, start=1)
        ],
    }


def _load_test_read(stored: calibration.StoredLoadTest) -> LoadTestRead:
    report = calibration.report_of(stored.row)
    return LoadTestRead(
        **CalibrationRead.model_validate(stored.row).model_dump(),
        report=CalibrationReportRead.model_validate(report),
        figure=load_test_figure(
            stored.test, stored.calibration, simulated=stored.source == "simulated"
        ),
    )


# The load-test routes come before /{instrument_id} so "load-test" is not read as an id.
@router.get(
    "/load-test/plan", response_model=LoadTestPlanRead, dependencies=[require_scope("read")]
)
def load_test_plan(
    masses_kg: MassesQuery = None,
    readings_per_step: Annotated[int, Query(ge=2, le=1000)] = 10,
    unload: bool = True,
) -> LoadTestPlanRead:
    """The steps an operator follows: masses ascending (loading), then descending (unloading)."""
    return LoadTestPlanRead(
        **_plan_read(calibration.plan(masses_kg or THESIS_MASSES_KG, readings_per_step, unload))
    )


@router.get(
    "/load-test/simulated",
    response_model=SimulatedLoadTestRead,
    dependencies=[require_scope("read")],
)
def simulated_load_test(
    masses_kg: MassesQuery = None,
    readings_per_step: Annotated[int, Query(ge=2, le=1000)] = 10,
    unload: bool = True,
    seed: Annotated[int, Query(ge=0, le=2**31 - 1)] = 0,
) -> SimulatedLoadTestRead:
    """Readings of a simulated scalpel for every planned step (for demos without hardware)."""
    test_plan = calibration.plan(masses_kg or THESIS_MASSES_KG, readings_per_step, unload)
    readings = calibration.simulated_readings(test_plan, seed)
    return SimulatedLoadTestRead(
        **_plan_read(test_plan),
        readings=[
            LoadStepReadings(mass_kg=r.mass_kg, direction=r.direction, readings=list(r.readings))
            for r in readings
        ],
    )


@router.get("", response_model=list[InstrumentRead], dependencies=[require_scope("read")])
def list_instruments(principal: CurrentPrincipal, session: DbSession) -> list[InstrumentRead]:
    rows = instruments.list_instruments(session, principal)
    return [InstrumentRead.model_validate(i) for i in rows]


@router.post(
    "", response_model=InstrumentRead, status_code=201, dependencies=[require_scope("write")]
)
def create_instrument(
    body: InstrumentCreate, principal: CurrentPrincipal, session: DbSession
) -> InstrumentRead:
    instrument = instruments.create_instrument(session, principal, **body.model_dump())
    return InstrumentRead.model_validate(instrument)


@router.get("/{instrument_id}", response_model=InstrumentRead, dependencies=[require_scope("read")])
def read_instrument(
    instrument_id: int, principal: CurrentPrincipal, session: DbSession
) -> InstrumentRead:
    return InstrumentRead.model_validate(
        instruments.get_instrument(session, principal, instrument_id)
    )


@router.patch(
    "/{instrument_id}", response_model=InstrumentRead, dependencies=[require_scope("write")]
)
def update_instrument(
    instrument_id: int, body: InstrumentUpdate, principal: CurrentPrincipal, session: DbSession
) -> InstrumentRead:
    changes = body.model_dump(exclude_unset=True)
    instrument = instruments.update_instrument(session, principal, instrument_id, changes=changes)
    return InstrumentRead.model_validate(instrument)


@router.post(
    "/{instrument_id}/calibrations",
    response_model=CalibrationRead,
    status_code=201,
    dependencies=[require_scope("write")],
)
def add_calibration(
    instrument_id: int, body: CalibrationCreate, principal: CurrentPrincipal, session: DbSession
) -> CalibrationRead:
    calibration = instruments.add_calibration(
        session, principal, instrument_id, **body.model_dump()
    )
    return CalibrationRead.model_validate(calibration)


@router.post(
    "/{instrument_id}/load-tests",
    response_model=LoadTestRead,
    status_code=201,
    dependencies=[require_scope("write")],
)
def run_load_test(
    instrument_id: int, body: LoadTestCreate, principal: CurrentPrincipal, session: DbSession
) -> LoadTestRead:
    """Fit a finished load test and store it as the instrument's newest calibration.

    The response holds the fitted numbers, the report and the plot, so a page needs no second
    request to show them.
    """
    test_plan = calibration.plan(body.masses_kg, body.readings_per_step, body.unload)
    steps = [
        calibration.StepReadings(s.mass_kg, s.direction, tuple(s.readings)) for s in body.steps
    ]
    stored = calibration.run_load_test(
        session,
        principal,
        instrument_id,
        test_plan=test_plan,
        steps=steps,
        source=body.source,
        note=body.note,
    )
    return _load_test_read(stored)


@router.get(
    "/{instrument_id}/calibrations/{calibration_id}/load-test",
    response_model=LoadTestRead,
    dependencies=[require_scope("read")],
)
def read_load_test(
    instrument_id: int, calibration_id: int, principal: CurrentPrincipal, session: DbSession
) -> LoadTestRead:
    """A calibration fitted from a load test, with its report and its plot."""
    stored = calibration.stored_load_test(session, principal, instrument_id, calibration_id)
    return _load_test_read(stored)
