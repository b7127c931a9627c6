"""Live ingest: local serial ports, ingest sessions (start, status, tare, stop), bridge socket."""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import AsyncIterator
from dataclasses import asdict
from functools import partial
from typing import Any

from fastapi import APIRouter, FastAPI, Query, Request, WebSocket
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from forceskill.api import sockets
from forceskill.api.deps import ReadPrincipal, read_principal, require_scope
from forceskill.api.error_responses import declare
from forceskill.api.schemas.ingest import (
    BridgeAck,
    BridgeBatch,
    BridgeBatchHeader,
    IngestSessionCreate,
    IngestSessionRead,
    RecordingDiscard,
    RecordingRead,
    SerialPortRead,
)
from forceskill.instrument.protocol import Protocol
from forceskill.instrument.sample_block import SampleBlock, SampleBlockError, decode_block
from forceskill.services import ingest
from forceskill.services.accounts.access import Principal
from forceskill.services.accounts.socket_auth import SocketCredential
from forceskill.services.errors import DomainError, InvalidInput
from forceskill.services.ingest.bridge import (
    MAX_BATCH_SAMPLES,
    MAX_MESSAGE_BYTES,
    split_binary_batch,
)
from forceskill.services.ingest.live import LiveHub
from forceskill.services.ingest.pipeline import PipelineSettings
from forceskill.services.ingest.recordings import discard_recording, list_recordings

logger = logging.getLogger(__name__)

_STATE_LOCK = threading.Lock()


def live_hub(app: FastAPI) -> LiveHub:
    """The app's live hub, created on first use."""
    with _STATE_LOCK:
        if not hasattr(app.state, "live_hub"):
            app.state.live_hub = LiveHub()
        return app.state.live_hub


def ingest_registry(app: FastAPI) -> ingest.IngestRegistry:
    """The app's ingest registry, created on first use."""
    hub = live_hub(app)
    with _STATE_LOCK:
        if not hasattr(app.state, "ingest_registry"):
            app.state.ingest_registry = ingest.IngestRegistry(
                app.state.session_factory,
                hub,
                extra_ports=app.state.settings.serial_port_patterns(),
                max_emulators=app.state.settings.max_emulators,
                max_emulators_per_user=app.state.settings.max_emulators_per_user,
                emulator_speed=app.state.settings.emulator_speed,
                abandoned_after_s=app.state.settings.abandoned_after_s,
            )
        return app.state.ingest_registry


@contextlib.asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    """On start, analyse what a previous process stored and left (not only once a batch
    comes); on stop, close the registry."""
    scale_out = app.state.settings.broker_url is not None
    starting = ingest_registry(app)
    if not scale_out:  # the only process: a serial stream still running was a dead one's
        await run_in_threadpool(starting.end_orphaned_serial)
    await run_in_threadpool(starting.recover, keep_sweeping=scale_out)
    yield
    registry = getattr(app.state, "ingest_registry", None)
    if registry is not None:
        await run_in_threadpool(registry.close, 30.0)


router = APIRouter(prefix="/ingest", tags=["ingest"], lifespan=_lifespan)


CurrentPrincipal = ReadPrincipal  # ingest use cases open their own transactions


# -- REST ------------------------------------------------------------------------------------


@router.get(
    "/ports",
    response_model=list[SerialPortRead],
    dependencies=[require_scope("ingest", read_principal)],
)
def list_ports(request: Request, principal: CurrentPrincipal) -> list[SerialPortRead]:
    return [
        SerialPortRead(**asdict(p), looks_like_scalpel=p.looks_like_scalpel)
        for p in ingest.list_ports(ingest_registry(request.app), principal)
    ]


@router.post(
    "/sessions",
    response_model=IngestSessionRead,
    status_code=201,
    dependencies=[require_scope("ingest", read_principal)],
    responses=declare(429),  # the server runs FORCESKILL_MAX_EMULATORS emulators already
)
def start_session(
    body: IngestSessionCreate, request: Request, principal: CurrentPrincipal
) -> IngestSessionRead:
    registry = ingest_registry(request.app)
    stream = ingest.start_serial(
        registry,
        principal,
        trial_id=body.trial_id,
        port=body.port,
        protocol=None if body.protocol == "auto" else Protocol(body.protocol),
        settings=PipelineSettings(body.incisions_per_trial, body.window_samples),
    )
    return IngestSessionRead.of(ingest.get_status(registry, principal, stream.id))


@router.get(
    "/sessions",
    response_model=list[IngestSessionRead],
    dependencies=[require_scope("ingest", read_principal)],
)
def list_sessions(
    request: Request,
    principal: CurrentPrincipal,
    trial_id: int | None = Query(None),
) -> list[IngestSessionRead]:
    registry = ingest_registry(request.app)
    rows = ingest.list_streams(registry, principal, trial_id=trial_id)
    return [IngestSessionRead.of(s) for s in rows]


@router.get(
    "/sessions/{session_id}",
    response_model=IngestSessionRead,
    dependencies=[require_scope("ingest", read_principal)],
)
def read_session(
    session_id: int, request: Request, principal: CurrentPrincipal
) -> IngestSessionRead:
    registry = ingest_registry(request.app)
    return IngestSessionRead.of(ingest.get_status(registry, principal, session_id))


@router.post(
    "/sessions/{session_id}/tare",
    response_model=IngestSessionRead,
    dependencies=[require_scope("ingest", read_principal)],
)
def tare_session(
    session_id: int, request: Request, principal: CurrentPrincipal
) -> IngestSessionRead:
    registry = ingest_registry(request.app)
    return IngestSessionRead.of(ingest.tare(registry, principal, session_id))


@router.post(
    "/sessions/{session_id}/stop",
    response_model=IngestSessionRead,
    dependencies=[require_scope("ingest", read_principal)],
)
def stop_session(
    session_id: int, request: Request, principal: CurrentPrincipal
) -> IngestSessionRead:
    registry = ingest_registry(request.app)
    return IngestSessionRead.of(ingest.stop(registry, principal, session_id))


@router.get(
    "/recordings",
    response_model=list[RecordingRead],
    dependencies=[require_scope("ingest", read_principal)],
)
def recordings(request: Request, principal: CurrentPrincipal) -> list[RecordingRead]:
    """Recording trials the caller may see with their running (else newest) session, newest
    first: what a station resumes, stops or discards after its browser was closed."""
    rows = list_recordings(ingest_registry(request.app), principal)
    return [RecordingRead(**asdict(r)) for r in rows]


@router.post(
    "/recordings/{trial_id}/discard",
    status_code=204,
    dependencies=[require_scope("ingest", read_principal)],
)
def discard(
    trial_id: int, body: RecordingDiscard, request: Request, principal: CurrentPrincipal
) -> None:
    """Stop the trial's sessions and delete it with its samples and incisions (409 when it
    holds another number of incisions than ``incisions``, or is no longer recording)."""
    discard_recording(ingest_registry(request.app), principal, trial_id, incisions=body.incisions)


# -- bridge ----------------------------------------------------------------------------------


@router.websocket("/bridge")
async def bridge_socket(websocket: WebSocket) -> None:
    """Batches in (binary, or JSON text), acknowledgements out; each ack is sent only after
    its batch is committed.

    Authenticated by the ``Authorization: Bearer`` header only; closed with 4401 when the
    token is revoked, with 4404 once its caller may no longer record into a trial it has
    stored batches for (see :mod:`forceskill.api.sockets` for every close code).
    """
    opened = await sockets.open_socket(websocket, allow_cookie=False, scope="ingest")
    if opened is not None:
        principal, credential = opened
        recorded: list[int] = []  # appended to on the loop; the re-check's thread copies it
        await sockets.run_guarded(
            websocket,
            credential,
            _bridge(websocket, principal, credential, recorded),
            access=partial(ingest.ensure_still_visible, trial_ids=recorded, scope="ingest"),
        )


def _batch(raw: str | bytes) -> tuple[BridgeBatchHeader, SampleBlock | list[Any]]:
    """A batch's header and samples: a binary message's block, or a JSON batch's rows."""
    try:
        if isinstance(raw, str):
            batch = BridgeBatch.model_validate_json(raw)
            return batch, batch.samples
        header, block = split_binary_batch(raw)
        parsed = BridgeBatchHeader.model_validate_json(header)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first.get("loc", ()))
        raise InvalidInput(f"invalid batch: {where}: {first.get('msg')}") from None
    try:
        samples = decode_block(block)
    except SampleBlockError as exc:
        raise InvalidInput(f"invalid batch: samples: {exc}") from None
    if len(samples) > MAX_BATCH_SAMPLES:
        raise InvalidInput(f"invalid batch: samples: at most {MAX_BATCH_SAMPLES} samples")
    return parsed, samples


async def _bridge(
    websocket: WebSocket, principal: Principal, credential: SocketCredential, recorded: list[int]
) -> None:
    """Store and acknowledge batches; ``recorded`` gets each trial a batch was stored for."""
    registry = ingest_registry(websocket.app)
    while True:
        batch, samples = _batch(await sockets.receive_message(websocket, MAX_MESSAGE_BYTES))
        try:
            ack = await run_in_threadpool(
                ingest.accept_batch,
                registry,
                principal,
                stream_id=batch.stream_id,
                trial_id=batch.trial_id,
                first_seq=batch.first_seq,
                samples=samples,
                gaps=[g.model_dump() for g in batch.gaps],
                device=batch.device.model_dump() if batch.device else None,
                counters=batch.counters.model_dump() if batch.counters else None,
                credential=credential,
            )
        except DomainError as exc:
            await sockets.refuse(websocket, exc, first_seq=batch.first_seq)
            return
        if batch.trial_id not in recorded:
            recorded.append(batch.trial_id)
        reply = BridgeAck(
            stream_id=ack.stream_id,
            first_seq=ack.first_seq,
            n_samples=ack.n_samples,
            duplicate=ack.duplicate,
        )
        await sockets.send(websocket, reply.model_dump())
