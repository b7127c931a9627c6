"""Instruments (sensorised scalpels) and their stored calibrations."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.instrument.calibration import CalibrationError, check_plausible
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal
from forceskill.services.errors import Conflict, InvalidInput, NotFound
from forceskill.storage.models import Calibration, Instrument, UserRole


def list_instruments(session: Session, principal: Principal) -> list[Instrument]:
    principal.require_scope("read")
    return list(session.scalars(select(Instrument).order_by(Instrument.serial)))


def get_instrument(session: Session, principal: Principal, instrument_id: int) -> Instrument:
    instrument = session.get(Instrument, instrument_id)
    if instrument is None:
        raise NotFound(f"no instrument with id {instrument_id}")
    return instrument


def create_instrument(
    session: Session, principal: Principal, *, serial: str, name: str, description: str = ""
) -> Instrument:
    principal.require_scope("write")
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    if session.scalar(select(Instrument.id).where(Instrument.serial == serial)) is not None:
        raise Conflict(f"an instrument with serial {serial!r} already exists")
    instrument = Instrument(serial=serial, name=name, description=description)
    session.add(instrument)
    session.flush()
    audit.record(session, principal.user, "create", "instrument", instrument.id, serial=serial)
    return instrument


def update_instrument(
    session: Session, principal: Principal, instrument_id: int, *, changes: dict[str, object]
) -> Instrument:
    principal.require_scope("write")
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    instrument = get_instrument(session, principal, instrument_id)
    for field, value in changes.items():
        setattr(instrument, field, value)
    session.flush()
    audit.record(session, principal.user, "update", "instrument", instrument.id)
    return instrument


def add_calibration(
    session: Session,
    principal: Principal,
    instrument_id: int,
    *,
    sensitivity_counts_per_n: float,
    offset_counts: float,
    nonlinearity_pct_fs: float | None = None,
    hysteresis_pct_fs: float | None = None,
    accuracy_pct_fs: float | None = None,
    full_scale_n: float | None = None,
    load_test: dict[str, Any] | None = None,
) -> Calibration:
    """Store a calibration; streams of this instrument use the newest one.

    Raises
    ------
    InvalidInput
        A sensitivity outside the physically plausible range
        (:func:`~forceskill.instrument.calibration.check_plausible`) or a non-finite offset.
    """
    principal.require_scope("write")
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    instrument = get_instrument(session, principal, instrument_id)
    try:
        check_plausible(sensitivity_counts_per_n, offset_counts)
    except CalibrationError as exc:
        raise InvalidInput(str(exc)) from None
    calibration = Calibration(
        instrument_id=instrument.id,
        sensitivity_counts_per_n=sensitivity_counts_per_n,
        offset_counts=offset_counts,
        nonlinearity_pct_fs=nonlinearity_pct_fs,
        hysteresis_pct_fs=hysteresis_pct_fs,
        accuracy_pct_fs=accuracy_pct_fs,
        full_scale_n=full_scale_n,
        load_test=load_test or {},
    )
    session.add(calibration)
    session.flush()
    audit.record(session, principal.user, "create", "calibration", calibration.id)
    return calibration
