"""tus 1.0 uploads of trial videos: OPTIONS, POST (creation), HEAD (offset), PATCH, DELETE.

``Tus-Resumable`` is checked by `api.tus.tus_resumable` (after the scope) and added to every
response by `api.tus.TusEnvelope`. A PATCH streams its body to a scratch file (never held in
memory, never past the upload's declared length) with no database transaction open, then
`services.media.uploads` stages and counts it; the last part is probed and attached to the
trial before the 204. A PATCH cut off by the client keeps what arrived.
"""

from __future__ import annotations

import uuid
from datetime import datetime
from email.utils import format_datetime
from pathlib import Path
from typing import Annotated

import anyio
from fastapi import APIRouter, Header, Request, Response
from starlette.requests import ClientDisconnect

from forceskill.api.deps import (
    CurrentPrincipal,
    DbSession,
    ReadPrincipal,
    public,
    read_principal,
    require_scope,
)
from forceskill.api.error_responses import declare
from forceskill.api.tus import OFFSET_STREAM, UPLOADS_PATH, tus_resumable
from forceskill.services.errors import DomainError, InvalidInput, PayloadTooLarge
from forceskill.services.media import uploads

router = APIRouter(prefix="/uploads", tags=["uploads"])

WRITE = [require_scope("write"), tus_resumable()]
STREAMED_WRITE = [require_scope("write", read_principal), tus_resumable()]
"""A PATCH resolves its caller in a read transaction of its own: none is held while it streams."""
WRITE_EVERY = 1 << 20
"""Bytes buffered before each write to the scratch file (in a thread)."""


class UnsupportedMediaType(DomainError):
    status_code = 415
    code = "unsupported_media_type"


def _http_date(moment: datetime) -> str:
    return format_datetime(moment, usegmt=True)


def _count(value: str | None, name: str) -> int:
    """A non-negative decimal header (at most 19 digits)."""
    if value is None or not value.isascii() or not value.isdigit() or len(value) > 19:
        raise InvalidInput(f"{name} must be a non-negative integer")
    return int(value)


@router.options("", status_code=204, dependencies=[public()])
def discover(request: Request) -> Response:
    """The server's tus version, extensions and largest upload."""
    settings = request.app.state.settings
    return Response(
        status_code=204,
        headers={
            "Tus-Version": uploads.TUS_VERSION,
            "Tus-Extension": uploads.TUS_EXTENSIONS,
            "Tus-Max-Size": str(settings.media_max_file_bytes),
        },
    )


@router.post("", status_code=201, dependencies=WRITE, responses=declare(412, 413))
def create(
    request: Request,
    principal: CurrentPrincipal,
    session: DbSession,
    upload_length: Annotated[str | None, Header()] = None,
    upload_defer_length: Annotated[str | None, Header()] = None,
    upload_metadata: Annotated[str, Header()] = "",
) -> Response:
    """Create an upload for a trial (metadata ``trial_id``, ``filetype``, optional
    ``offset_s``, ``sync_error_s``); its ``Upload-Length``, or ``Upload-Defer-Length: 1`` to
    declare it in a later PATCH (a recording in progress); 403 without video consent, 413 over
    a limit."""
    if upload_defer_length is not None and upload_length is None:
        if upload_defer_length != "1":
            raise InvalidInput("Upload-Defer-Length must be 1")
        length = None
    else:
        length = _count(upload_length, "Upload-Length (or Upload-Defer-Length: 1)")
        if length == 0:
            raise InvalidInput("Upload-Length must be more than 0 bytes")
    metadata = uploads.upload_metadata(uploads.parse_metadata(upload_metadata))
    upload = uploads.create_upload(
        session, principal, request.app.state.settings, length=length, metadata=metadata
    )
    return Response(
        status_code=201,
        headers={
            "Location": f"{UPLOADS_PATH}/{upload.id}",
            "Upload-Expires": _http_date(upload.expires_at),
            "Upload-Offset": "0",
        },
    )


@router.head("/{upload_id}", dependencies=WRITE, responses=declare(412))
def offset(upload_id: str, principal: CurrentPrincipal, session: DbSession) -> Response:
    """The bytes received so far (resume from there)."""
    upload = uploads.get_upload(session, principal, upload_id)
    headers = {
        "Upload-Offset": str(upload.received),
        "Upload-Expires": _http_date(upload.expires_at),
        "Cache-Control": "no-store",
    }
    if upload.length is None:
        headers["Upload-Defer-Length"] = "1"
    else:
        headers["Upload-Length"] = str(upload.length)
    return Response(status_code=200, headers=headers)


async def _receive(request: Request, scratch: anyio.Path, room: int) -> int:
    """Stream the body into `scratch`; the bytes received (what arrived, if the client cut the
    request off: a resumed upload continues after them).

    413 as soon as the body passes `room` (the bytes the upload still lacks); nothing is kept.
    """
    size, buffer = 0, bytearray()
    async with await scratch.open("wb") as file:
        try:
            async for piece in request.stream():
                size += len(piece)
                if size > room:
                    raise PayloadTooLarge(
                        f"the PATCH passes the upload's declared length ({room} bytes left)"
                    )
                buffer += piece
                if len(buffer) >= WRITE_EVERY:
                    await file.write(bytes(buffer))
                    buffer.clear()
        except ClientDisconnect:
            pass
        await file.write(bytes(buffer))
    return size


@router.patch(
    "/{upload_id}",
    status_code=204,
    dependencies=STREAMED_WRITE,
    responses=declare(412, 413, 415),
)
async def patch(
    upload_id: str,
    request: Request,
    principal: ReadPrincipal,
    upload_offset: Annotated[str | None, Header()] = None,
    upload_length: Annotated[str | None, Header()] = None,
    content_type: Annotated[str, Header()] = "",
) -> Response:
    """Append bytes at ``Upload-Offset`` (409 if it is not the bytes received); an upload
    created with ``Upload-Defer-Length: 1`` declares its ``Upload-Length`` in a PATCH."""
    if content_type.split(";", 1)[0].strip().lower() != OFFSET_STREAM:
        raise UnsupportedMediaType(f"a PATCH's Content-Type must be {OFFSET_STREAM}")
    at = _count(upload_offset, "Upload-Offset")
    declared = None if upload_length is None else _count(upload_length, "Upload-Length")
    state = request.app.state
    factory, store, settings = state.session_factory, state.media_store, state.settings
    upload = await anyio.to_thread.run_sync(
        uploads.check_patch, factory, principal, settings, upload_id, at, declared
    )
    scratch = anyio.Path(store.scratch_dir()) / f"{upload_id}-{uuid.uuid4().hex[:8]}.part"
    try:
        size = await _receive(request, scratch, uploads.room(settings, upload, declared))
        length = upload.length
        if size or (declared is not None and length is None):
            length = await anyio.to_thread.run_sync(
                uploads.accept_part, factory, store, settings, upload, at, Path(scratch), size,
                declared,
            )  # fmt: skip
    finally:
        await scratch.unlink(missing_ok=True)
    received = at + size
    if received == length:  # also an empty PATCH retrying a failed completion
        await anyio.to_thread.run_sync(uploads.finish, factory, store, principal, upload_id)
    headers = {"Upload-Offset": str(received)}
    if length is None or received < length:
        expires = await anyio.to_thread.run_sync(uploads.expires_at, factory, upload_id)
        if expires is not None:
            headers["Upload-Expires"] = _http_date(expires)
    return Response(status_code=204, headers=headers)


@router.delete("/{upload_id}", status_code=204, dependencies=WRITE, responses=declare(412))
def terminate(
    upload_id: str, request: Request, principal: CurrentPrincipal, session: DbSession
) -> Response:
    """Give up an upload: its row and staged bytes are removed."""
    uploads.terminate(session, principal, request.app.state.media_store, upload_id)
    return Response(status_code=204)
