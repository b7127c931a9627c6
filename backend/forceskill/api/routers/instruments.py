"""Instruments and their calibrations."""

from __future__ import annotations

from fastapi import APIRouter

from forceskill.api.deps import CurrentPrincipal, DbSession
from forceskill.api.schemas.catalog import (
    CalibrationCreate,
    CalibrationRead,
    InstrumentCreate,
    InstrumentRead,
    InstrumentUpdate,
)
from forceskill.services import instruments

router = APIRouter(prefix="/instruments", tags=["instruments"])


@router.get("", response_model=list[InstrumentRead])
def list_instruments(principal: CurrentPrincipal, session: DbSession) -> list[InstrumentRead]:
    rows = instruments.list_instruments(session, principal)
    return [InstrumentRead.model_validate(i) for i in rows]


@router.post("", response_model=InstrumentRead, status_code=201)
def create_instrument(
    body: InstrumentCreate, principal: CurrentPrincipal, session: DbSession
) -> InstrumentRead:
    instrument = instruments.create_instrument(session, principal, **body.model_dump())
    return InstrumentRead.model_validate(instrument)


@router.get("/{instrument_id}", response_model=InstrumentRead)
def read_instrument(
    instrument_id: int, principal: CurrentPrincipal, session: DbSession
) -> InstrumentRead:
    return InstrumentRead.model_validate(
        instruments.get_instrument(session, principal, instrument_id)
    )


@router.patch("/{instrument_id}", response_model=InstrumentRead)
def update_instrument(
    instrument_id: int, body: InstrumentUpdate, principal: CurrentPrincipal, session: DbSession
) -> InstrumentRead:
    changes = body.model_dump(exclude_unset=True)
    instrument = instruments.update_instrument(session, principal, instrument_id, changes=changes)
    return InstrumentRead.model_validate(instrument)


@router.post("/{instrument_id}/calibrations", response_model=CalibrationRead, status_code=201)
def add_calibration(
    instrument_id: int, body: CalibrationCreate, principal: CurrentPrincipal, session: DbSession
) -> CalibrationRead:
    calibration = instruments.add_calibration(
        session, principal, instrument_id, **body.model_dump()
    )
    return CalibrationRead.model_validate(calibration)
