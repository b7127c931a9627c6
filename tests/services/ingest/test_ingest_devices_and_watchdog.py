"""A wrong port never fails silently, and the calibration follows the connected device (issue 11).

The watchdog is driven by a fake clock; the end-to-end tests read real pseudo-terminals (a
silent one, one that sends another device's text, and scalpel-emu with its serial number).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from sqlalchemy.orm import Session, sessionmaker
from tests import factories

from forceskill.instrument.emulator import EmulatorOptions, run_emulator
from forceskill.instrument.protocol import DeviceInfo, Protocol, encode_info_frame
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.ingest import IngestRegistry, start_serial, stop
from forceskill.services.ingest.devices import calibration_for_device
from forceskill.services.ingest.live import LiveHub
from forceskill.services.ingest.watchdog import NoDataWatchdog, WatchdogSettings, classify
from forceskill.storage.models import Calibration, Incision, Instrument, Side, Trial, UserRole
from forceskill.storage.models_ingest import IngestState, IngestStream

pytestmark = pytest.mark.timeout(120)


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class RecordingHub(LiveHub):
    """A hub that also keeps every published event, in order."""

    def __init__(self) -> None:
        super().__init__()
        self.events: list[dict[str, Any]] = []

    def publish(self, trial_id: int, message: dict[str, Any]) -> None:
        self.events.append(message)
        super().publish(trial_id, message)


# -- the watchdog on a fake clock ------------------------------------------------------------


def test_the_watchdog_warns_once_after_2_s_rearms_on_data_and_gives_up_after_15_s() -> None:
    clock = FakeClock()
    dog = NoDataWatchdog("/dev/ttyS0", WatchdogSettings(clock=clock))
    clock.now += 1.9
    assert dog.check(b"", None) is None
    clock.now += 0.1
    warning = dog.check(b"", None)
    assert warning is not None and not warning.fail and warning.received == "nothing"
    assert "/dev/ttyS0" in warning.message and "nothing" in warning.message
    assert dog.check(b"", None) is None  # once per silence
    dog.valid_samples()
    clock.now += 14.0
    assert dog.check(b"\x13\x37", None) is not None  # silent again: warned again
    clock.now += 0.9
    assert dog.check(b"", None) is None
    clock.now += 0.1
    failure = dog.check(b"\x13\x37\xff", None)
    assert failure is not None and failure.fail and failure.received == "garbage"
    assert "/dev/ttyS0" in failure.message and "stopped" in failure.message
    assert dog.check(b"", None) is None


def test_what_arrived_instead_is_named() -> None:
    text_scalpel = b"A0131C3A2 R0131B0F0\r\n" * 3
    framed_scalpel = encode_info_frame(DeviceInfo(1, "1.0.0", "X", 30, Protocol.FRAMED))
    assert classify(b"", None) == "nothing"
    assert classify(bytes(range(200, 256)) * 2, None) == "garbage"
    assert classify(b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9\r\n" * 2, None) == (
        "wrong_protocol"
    )
    assert classify(text_scalpel, Protocol.FRAMED) == "wrong_protocol"
    assert classify(framed_scalpel, Protocol.TEXT) in {"garbage", "wrong_protocol"}


def test_watchdog_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="warn_after_s"):
        WatchdogSettings(warn_after_s=15, fail_after_s=2)


# -- real ports ------------------------------------------------------------------------------


def recording_trial(db: sessionmaker[Session], world: factories.World, **fields: Any) -> int:
    with db() as session:
        trial = factories.recording_trial(session, world.subject.id, **fields)
        session.commit()
        return trial.id


def trainee(world: factories.World) -> Principal:
    return Principal(world.trainee, ROLE_SCOPES[UserRole.TRAINEE], "session")


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def registry(db: sessionmaker[Session], clock: FakeClock) -> Iterator[IngestRegistry]:
    """Serial sessions on pseudo-terminals, their watchdog on the fake clock (2 s, 15 s)."""
    registry = IngestRegistry(
        db,
        RecordingHub(),
        watchdog=WatchdogSettings(clock=clock),
        identify_timeout_s=0.2,
        extra_ports=["/dev/pts/*"],
    )
    yield registry
    registry.close(timeout=30)


def wait_until(condition: Callable[[], bool], what: str, timeout: float = 30) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def ended(db: sessionmaker[Session], stream_pk: int) -> IngestStream:
    def done() -> bool:
        with db() as session:
            return session.get(IngestStream, stream_pk).state is not IngestState.RUNNING

    wait_until(done, "the session to end")
    with db() as session:
        return session.get(IngestStream, stream_pk)


@pytest.mark.parametrize(
    ("sent", "received"),
    [(b"", "nothing"), (b"OK\r\n+CSQ: 12,99\r\nRING\r\n", "wrong_protocol")],
)
def test_a_silent_or_foreign_port_warns_naming_it_then_the_session_stops_failed(
    db, world, registry, clock, sent: bytes, received: str
) -> None:
    trial_id = recording_trial(db, world)
    master, slave = os.openpty()
    port = os.ttyname(slave)
    try:
        stream = start_serial(registry, trainee(world), trial_id=trial_id, port=port)
        if sent:
            os.write(master, sent)
            session = registry.serial_session(stream.id)
            wait_until(lambda: session.bytes_read >= len(sent), "the bytes to be read")
        clock.now += 2.0
        wait_until(lambda: any(e["type"] == "warning" for e in registry.hub.events), "warning")
        clock.now += 13.0
        row = ended(db, stream.id)
    finally:
        os.close(master)
        os.close(slave)
    assert row.state is IngestState.FAILED and port in row.error
    warnings = [w for w in row.warnings if w["kind"] == "no_data"]
    assert len(warnings) == 1 and port in warnings[0]["message"]
    events = [e for e in registry.hub.events if e["type"] in ("warning", "ingest_ended")]
    assert [e["type"] for e in events][-2:] == ["warning", "ingest_ended"]
    warning, end = events[-2:]
    assert warning["code"] == "no_data" and warning["port"] == port
    assert warning["received"] == received and port in warning["message"]
    assert end["state"] == "failed" and port in end["error"]


def test_only_listed_ports_are_opened(db, world, registry) -> None:
    trial_id = recording_trial(db, world)
    for port in ("loop://", "socket://127.0.0.1:9", "/etc/hostname", "/dev/ttyS77"):
        with pytest.raises(InvalidInput, match="not a serial port of the server"):
            start_serial(registry, trainee(world), trial_id=trial_id, port=port)


def scalpel(db: sessionmaker[Session], serial: str, sensitivity: float | None) -> tuple[int, int]:
    """A registered instrument (and its calibration): (instrument id, calibration id or 0)."""
    with db() as session:
        instrument = Instrument(serial=serial, name=f"scalpel {serial}")
        if sensitivity is not None:
            instrument.calibrations.append(
                Calibration(sensitivity_counts_per_n=sensitivity, offset_counts=0.0)
            )
        session.add(instrument)
        session.commit()
        calibration = instrument.calibrations[0].id if instrument.calibrations else 0
        return instrument.id, calibration


def test_the_connected_scalpel_brings_its_own_calibration_not_the_trials(
    db, world, registry
) -> None:
    emu_id, emu_calibration = scalpel(db, "EMU-0001", 3752.0)
    other_id, other_calibration = scalpel(db, "SC-7", 3100.0)
    # the trial was created for SC-7, but scalpel-emu (EMU-0001) is what is plugged in
    trial_id = recording_trial(db, world, instrument_id=other_id, calibration_id=other_calibration)
    with run_emulator(EmulatorOptions(rate_hz=200)) as emu:
        stream = start_serial(registry, trainee(world), trial_id=trial_id, port=emu.path)
        stop(registry, trainee(world), stream.id)
    assert stream.device_serial == "EMU-0001" and stream.calibration_id == emu_calibration
    assert not stream.nominal_calibration and stream.sensitivity_counts_per_n == 3752.0
    with db() as session:
        trial = session.get(Trial, trial_id)
        assert (trial.instrument_id, trial.calibration_id) == (emu_id, emu_calibration)


def test_an_unregistered_scalpel_records_nominal_with_a_warning_never_another_calibration(
    db, world, registry
) -> None:
    emu_id, emu_calibration = scalpel(db, "EMU-0001", 3000.0)
    trial_id = recording_trial(db, world, instrument_id=emu_id, calibration_id=emu_calibration)
    with run_emulator(EmulatorOptions(rate_hz=200, serial_number="EMU-0999")) as emu:
        stream = start_serial(registry, trainee(world), trial_id=trial_id, port=emu.path)
        stop(registry, trainee(world), stream.id)
    assert stream.device_serial == "EMU-0999" and stream.calibration_id is None
    assert stream.nominal_calibration and stream.sensitivity_counts_per_n == 3752.0
    (warning,) = stream.warnings
    assert warning["kind"] == "nominal_calibration" and "EMU-0999" in warning["message"]
    with db() as session:
        trial = session.get(Trial, trial_id)
        assert trial.calibration_id is None and "EMU-0999" in trial.notes


def test_device_calibration_rules(db, world) -> None:
    scalpel(db, "SC-1", 3500.0)
    scalpel(db, "SC-2", None)
    scalpel(db, "SC-3", 1e-320)  # stored before plausibility checks existed
    with db() as session:
        assert calibration_for_device(session, "SC-1").sensitivity_counts_per_n == 3500.0
        for serial, reason in [
            (None, "did not report a serial number"),
            ("NOPE", "no instrument is registered with serial NOPE"),
            ("SC-2", "has no calibration yet"),
            ("SC-3", "is unusable"),
        ]:
            chosen = calibration_for_device(session, serial)
            assert chosen.nominal and chosen.sensitivity_counts_per_n == 3752.0
            assert chosen.nominal_reason is not None and reason in chosen.nominal_reason


def test_a_trial_cut_with_another_instrument_refuses_a_different_device(db, world) -> None:
    other_id, other_calibration = scalpel(db, "SC-7", 3100.0)
    scalpel(db, "SC-8", 3200.0)
    trial_id = recording_trial(db, world, instrument_id=other_id, calibration_id=other_calibration)
    with db() as session:
        trial = session.get(Trial, trial_id)
        trial.incisions.append(
            Incision(
                index=1,
                excision_number=1,
                side=Side.UPPER,
                sample_rate_hz=30.0,
                force_n=[0.0, 1.0],
                force_normalised=[0.0, 0.1],
            )
        )
        session.flush()
        with pytest.raises(Conflict, match="another instrument"):
            calibration_for_device(session, "SC-8").apply_to(trial)
        calibration_for_device(session, "SC-7").apply_to(trial)  # the same one is fine
