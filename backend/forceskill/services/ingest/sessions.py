"""Serial ingest sessions: the server opens one of its own serial ports (or the emulator).

Only a device that :func:`list_ports` offers (a USB serial device of this machine, where a
scalpel plugs in, a path the operator allows with ``FORCESKILL_SERIAL_PORTS``, or
``"emulator"``) is ever opened; a built-in UART (``/dev/ttyS0``: a console, a modem, other
equipment) only when the operator lists it. A port is opened as a device path
(``serial.Serial``), never as a pyserial URL: a ``socket://``, ``loop://`` or ``hwgrep://``
string, a file path or any unlisted device is refused before anything is opened, so a caller
cannot make the server connect anywhere. Each emulator is a process, so their number is bounded
per account and per server process (:meth:`IngestRegistry.reserve_emulator`) before one starts.
On start the firmware's info reply names the device; its instrument and calibration are used
(:mod:`forceskill.services.ingest.devices`). Also here: status, tare and stop of any stream
(serial or bridge).
"""

from __future__ import annotations

import contextlib
import glob
import logging
from uuid import uuid4

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill import reference_data
from forceskill.instrument.emulator import (
    EmulatorError,
    EmulatorOptions,
    firmware_dir,
    run_emulator,
)
from forceskill.instrument.ports import SerialPortInfo, list_serial_ports
from forceskill.instrument.protocol import DeviceInfo, Protocol
from forceskill.instrument.reader import ScalpelConnectionError, ScalpelReader
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, can_read_subject
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.ingest.devices import calibration_for_device, stream_calibration
from forceskill.services.ingest.pipeline import PipelineSettings, StreamPipeline
from forceskill.services.ingest.registry import IngestRegistry, fit_completed_trial
from forceskill.services.ingest.serial import SerialIngest
from forceskill.services.ingest.streams import (
    EMULATOR_PORT,
    StreamStatus,
    new_stream,
    stream_for,
    trial_for_ingest,
)
from forceskill.storage.base import utcnow
from forceskill.storage.engine import transaction
from forceskill.storage.models_ingest import IngestSource, IngestState, IngestStream

logger = logging.getLogger(__name__)

EMULATOR_REPLAY_TRIAL = "E"  # a reference trial with 12 incisions


def _port_info(device: str, description: str, hwid: str) -> SerialPortInfo:
    return SerialPortInfo(
        device=device,
        description=description,
        hwid=hwid,
        vid=None,
        pid=None,
        serial_number=None,
        manufacturer=None,
        product=None,
    )


def available_ports(registry: IngestRegistry) -> list[SerialPortInfo]:
    """This machine's USB serial devices, the operator's extra paths, and the emulator if built.

    Extra paths are glob patterns (``/dev/serial/by-id/*``); only existing paths are listed.
    """
    machine = {p.device: p for p in list_serial_ports()}
    ports = [p for p in machine.values() if p.is_usb]
    listed = {p.device for p in ports}
    configured = {path for pattern in registry.extra_ports for path in glob.glob(pattern)}
    extra = [
        machine.get(path) or _port_info(path, "allowed by FORCESKILL_SERIAL_PORTS", "configured")
        for path in sorted(configured - listed)
    ]
    try:
        firmware_dir()
    except EmulatorError:
        return [*ports, *extra]
    emulator = _port_info(
        EMULATOR_PORT,
        "scalpel-emu: the firmware core on a pseudo-terminal (synthetic trial)",
        "emulator",
    )
    return [*ports, *extra, emulator]


def list_ports(registry: IngestRegistry, principal: Principal) -> list[SerialPortInfo]:
    """The ports a session may be started on (see :func:`available_ports`)."""
    principal.require_scope("ingest")
    return available_ports(registry)


def _check_port(registry: IngestRegistry, port: str) -> None:
    if port not in {p.device for p in available_ports(registry)}:
        raise InvalidInput(
            "this is not a serial port of the server; pick one from /api/v1/ingest/ports",
            details={"port": port[:255]},
        )


def start_serial(
    registry: IngestRegistry,
    principal: Principal,
    *,
    trial_id: int,
    port: str,
    protocol: Protocol | None = None,
    settings: PipelineSettings | None = None,
) -> IngestStream:
    """Open ``port`` (or start the emulator) and record it into the trial in the background.

    Raises
    ------
    NotFound, Forbidden
        Unknown trial, or one the caller may not record into.
    Conflict
        The trial is not recording, another serial session records it, or it has incisions
        of another instrument than the one connected.
    InvalidInput
        The port is not one of :func:`list_ports`, or it cannot be opened.
    Conflict, TooManyRequests
        An emulator beyond the account's or the server's limit (nothing is started).
    """
    settings = settings or PipelineSettings()
    with transaction(registry.session_factory) as session:
        trial = trial_for_ingest(session, principal, trial_id)
        _check_port(registry, port)
        if trial.id in registry.running_trials():
            raise Conflict(
                f"trial {trial.label} is already being recorded; stop that session first"
            )
        if len(trial.incisions) >= settings.incisions_per_trial:
            raise Conflict(f"trial {trial.label} already has {len(trial.incisions)} incisions")
        rate = trial.sample_rate_hz
        reference_force_n = trial.reference_force_n
    resources = contextlib.ExitStack()
    device_port = port
    slot = None
    if port == EMULATOR_PORT:
        slot = registry.reserve_emulator(principal.user.id)
        resources.callback(registry.release_emulator, slot)  # runs last: the process has ended
        # The emulated scalpel replays a real reference trial, scaled by the trial's reference
        # force so that its normalised forces are the published ones.
        options = EmulatorOptions(
            protocol=(protocol or Protocol.FRAMED).value,
            rate_hz=round(rate),
            script=reference_data.data_dir() / "forces.csv",
            trial=EMULATOR_REPLAY_TRIAL,
            force_scale=reference_force_n,
            speed=registry.emulator_speed,
            wait_for_tare=True,  # cuts once tared at rest, as a trainee would (the page tares)
        )
        try:
            device_port = resources.enter_context(run_emulator(options)).path
        except BaseException as exc:
            resources.close()
            if isinstance(exc, EmulatorError):
                raise InvalidInput(f"the emulator could not be started: {exc}") from None
            raise
    try:
        reader = registry.reader_factory(device_port, protocol=protocol, nominal_rate_hz=rate)
        reader.open()
    except BaseException as exc:
        resources.close()
        if isinstance(exc, ScalpelConnectionError):
            raise InvalidInput(f"{exc}; pick another port from /api/v1/ingest/ports") from None
        raise
    try:
        info = _identify(reader, registry.identify_timeout_s)
        with transaction(registry.session_factory) as session:
            trial = trial_for_ingest(session, principal, trial_id)
            stream = new_stream(
                session,
                principal,
                trial,
                calibration_for_device(
                    session,
                    info.serial_number if info else None,
                    info.firmware_version if info else None,
                ),
                stream_id=f"serial-{uuid4().hex[:16]}",
                source=IngestSource.SERIAL,
                settings=settings,
                port=port,
                protocol=protocol.value if protocol else None,
            )
            pipeline = StreamPipeline(stream, trial, registry.hub)
            if slot is not None:
                slot.stream_pk, slot.trial_id = stream.id, trial.id
    except BaseException:
        reader.close()
        resources.close()
        raise
    ingest = SerialIngest(
        registry.session_factory,
        pipeline,
        reader,
        on_complete=lambda trial_id: fit_completed_trial(
            registry.session_factory, registry.hub, trial_id
        ),
        on_close=resources.close,
        watchdog=registry.watchdog,
    )
    registry.add_serial(ingest)
    ingest.start()
    return stream


def _identify(reader: ScalpelReader, timeout: float) -> DeviceInfo | None:
    """The firmware's info reply (serial number, version), or None if the device is silent.

    The original scalpel does not answer; a wrong port neither (the watchdog then reports it).
    Samples that arrive meanwhile are kept for the session.
    """
    try:
        return reader.request_info(timeout)
    except ScalpelConnectionError:
        logger.info("the device on %s did not identify itself", reader.port)
        return None


def _status(registry: IngestRegistry, session: Session, stream: IngestStream) -> StreamStatus:
    """The status, with gaps and the trial's incision count loaded (usable after the session)."""
    session.refresh(stream)
    list(stream.gaps)
    serial = registry.serial_session(stream.id)
    pipeline = serial.pipeline if serial is not None else registry.pipeline(stream.stream_id)
    # the stored state read first: a thread still finishing after its ended row is not live
    live = pipeline is not None and stream.state is IngestState.RUNNING
    return StreamStatus(
        stream=stream,
        live=live,
        rate_hz=pipeline.rate_hz if pipeline is not None and live else None,
        trial_incisions=len(stream.trial.incisions),
        device=stream_calibration(session, stream),
    )


def get_status(registry: IngestRegistry, principal: Principal, stream_pk: int) -> StreamStatus:
    """A stream's counters, gaps, warnings and incisions so far."""
    with transaction(registry.session_factory) as session:
        return _status(registry, session, stream_for(session, principal, stream_pk))


def list_streams(
    registry: IngestRegistry, principal: Principal, *, trial_id: int | None
) -> list[StreamStatus]:
    """Streams the caller may see (the newest 200), optionally of one trial."""
    principal.require_scope("ingest")
    stmt = select(IngestStream).order_by(IngestStream.id.desc()).limit(200)
    if trial_id is not None:
        stmt = stmt.where(IngestStream.trial_id == trial_id)
    with transaction(registry.session_factory) as session:
        visible = [
            s
            for s in session.scalars(stmt)
            if can_read_subject(session, principal, s.trial.subject)
        ]
        return [_status(registry, session, s) for s in visible]


def tare(registry: IngestRegistry, principal: Principal, stream_pk: int) -> StreamStatus:
    """Re-tare a running stream from its next sample, unless the live force says the blade is
    pressed or moving (``TareRefused``, 409, nothing changed). A bridge stream analysed by
    another process has no live force here and is tared unjudged; its compensator still keeps
    the previous zero if the tare window is not quiet."""
    with transaction(registry.session_factory) as session:
        stream = stream_for(session, principal, stream_pk)
        serial = registry.serial_session(stream.id)
        if serial is not None:
            at = serial.tare()
        else:
            if stream.state is not IngestState.RUNNING:
                raise Conflict(f"ingest session {stream.id} is {stream.state.value}")
            with registry.stream_lock(stream.stream_id):
                pipeline = registry.pipeline(stream.stream_id)
                if pipeline is not None:
                    pipeline.check_tare()
                at = 0 if stream.last_seq is None else stream.last_seq + 1
                tares = [*stream.settings.get("tare_seqs", []), at]
                stream.settings = {**stream.settings, "tare_seqs": tares}
                if pipeline is not None:
                    pipeline.tare_seqs.append(at)
        logger.info("stream %s re-tared from seq %d", stream.stream_id, at)
        audit.record(session, principal.user, "tare", "ingest_stream", stream.id, seq=at)
    return get_status(registry, principal, stream_pk)


def stop(registry: IngestRegistry, principal: Principal, stream_pk: int) -> StreamStatus:
    """Stop a stream: a serial session commits and closes its port; a bridge is refused further."""
    with transaction(registry.session_factory) as session:
        stream = stream_for(session, principal, stream_pk)
        serial = registry.serial_session(stream.id)
        if serial is None:
            with registry.stream_lock(stream.stream_id):
                if stream.state is IngestState.RUNNING:
                    stream.state = IngestState.STOPPED
                    stream.ended_at = utcnow()
                registry.drop_pipeline(stream.stream_id)
        audit.record(session, principal.user, "stop", "ingest_stream", stream.id)
    if serial is not None:
        serial.stop()
    return get_status(registry, principal, stream_pk)
