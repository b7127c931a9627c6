"""The instrument and calibration of a stream follow the device that is actually connected.

When a stream starts, the device's serial number (from the firmware's info reply, or the
bridge's ``device`` message) names the instrument; the stream then uses that instrument's newest
calibration. It is never a default: a trial created for another instrument, or a device that
does not identify itself or is not registered, records with the nominal calibration (thesis
unit, 3,752 counts/N), flagged as nominal with a warning that says why, so forces are marked
approximate instead of being silently converted with some other scalpel's numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.instrument.calibration import NOMINAL_SENSITIVITY, CalibrationError, check_plausible
from forceskill.services.errors import Conflict
from forceskill.storage.models import Calibration, Instrument, Trial
from forceskill.storage.models_ingest import IngestStream

NOMINAL_NOTE = (
    "Recorded with the nominal calibration ({:.0f} counts/N): {}; forces are approximate."
)


@dataclass(frozen=True)
class DeviceCalibration:
    """What a stream records with: the device, its instrument, its calibration (or nominal)."""

    device_serial: str | None
    firmware_version: str | None
    instrument_id: int | None
    instrument_name: str | None
    calibration_id: int | None
    sensitivity_counts_per_n: float
    offset_counts: float
    nominal_reason: str | None = None

    @property
    def nominal(self) -> bool:
        return self.calibration_id is None

    def warnings(self) -> list[dict[str, Any]]:
        """The stream's first warnings (why the calibration is nominal, if it is)."""
        if self.nominal_reason is None:
            return []
        return [
            {
                "kind": "nominal_calibration",
                "seq": 0,
                "value": self.sensitivity_counts_per_n,
                "message": self.note(),
            }
        ]

    def note(self) -> str:
        return NOMINAL_NOTE.format(self.sensitivity_counts_per_n, self.nominal_reason)

    def apply_to(self, trial: Trial) -> None:
        """Record the connected instrument on the trial (refused if it has another's cuts).

        Raises
        ------
        Conflict
            The trial already has incisions recorded with a different instrument.
        """
        if trial.incisions and trial.instrument_id != self.instrument_id:
            raise Conflict(
                f"trial {trial.label} was recorded with another instrument; the connected "
                f"device is {self.device_serial or 'unidentified'}: start a new trial"
            )
        trial.instrument_id = self.instrument_id
        trial.calibration_id = self.calibration_id
        if self.nominal_reason is not None and self.note() not in trial.notes:
            trial.notes = f"{trial.notes}\n{self.note()}".strip()

    def summary(self) -> dict[str, Any]:
        """``instrument`` and ``calibration`` as the session read and ``hello`` show them."""
        return {
            "instrument": (
                {
                    "id": self.instrument_id,
                    "name": self.instrument_name,
                    "serial": self.device_serial,
                }
                if self.instrument_id is not None
                else None
            ),
            "calibration": {
                "id": self.calibration_id,
                "sensitivity_counts_per_n": self.sensitivity_counts_per_n,
                "offset_counts": self.offset_counts,
                "nominal": self.nominal,
            },
        }


def _nominal(
    serial: str | None, firmware: str | None, reason: str, instrument: Instrument | None
) -> DeviceCalibration:
    return DeviceCalibration(
        device_serial=serial,
        firmware_version=firmware,
        instrument_id=instrument.id if instrument is not None else None,
        instrument_name=instrument.name if instrument is not None else None,
        calibration_id=None,
        sensitivity_counts_per_n=NOMINAL_SENSITIVITY,
        offset_counts=0.0,
        nominal_reason=reason,
    )


def calibration_for_device(
    session: Session, serial: str | None, firmware_version: str | None = None
) -> DeviceCalibration:
    """The instrument registered under ``serial`` and its newest plausible calibration."""
    if not serial:
        return _nominal(None, firmware_version, "the device did not report a serial number", None)
    instrument = session.scalar(select(Instrument).where(Instrument.serial == serial))
    if instrument is None:
        return _nominal(
            serial, firmware_version, f"no instrument is registered with serial {serial}", None
        )
    row = session.scalar(
        select(Calibration)
        .where(Calibration.instrument_id == instrument.id)
        .order_by(Calibration.id.desc())
    )
    if row is None:
        return _nominal(
            serial, firmware_version, f"instrument {serial} has no calibration yet", instrument
        )
    try:
        check_plausible(row.sensitivity_counts_per_n, row.offset_counts)
    except CalibrationError as exc:
        return _nominal(
            serial,
            firmware_version,
            f"calibration {row.id} of {serial} is unusable ({exc})",
            instrument,
        )
    return DeviceCalibration(
        device_serial=serial,
        firmware_version=firmware_version,
        instrument_id=instrument.id,
        instrument_name=instrument.name,
        calibration_id=row.id,
        sensitivity_counts_per_n=row.sensitivity_counts_per_n,
        offset_counts=row.offset_counts,
    )


def stream_calibration(session: Session, stream: IngestStream) -> dict[str, Any]:
    """``instrument`` and ``calibration`` of a stored stream (``hello`` and session reads)."""
    row = session.get(Calibration, stream.calibration_id) if stream.calibration_id else None
    instrument = row.instrument if row is not None else None
    if instrument is None and stream.device_serial:
        instrument = session.scalar(
            select(Instrument).where(Instrument.serial == stream.device_serial)
        )
    return DeviceCalibration(
        device_serial=stream.device_serial,
        firmware_version=stream.firmware_version,
        instrument_id=instrument.id if instrument is not None else None,
        instrument_name=instrument.name if instrument is not None else None,
        calibration_id=stream.calibration_id,
        sensitivity_counts_per_n=stream.sensitivity_counts_per_n,
        offset_counts=stream.offset_counts,
    ).summary()
