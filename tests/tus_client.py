"""A few lines of tus 1.0 over any httpx-style client (TestClient or httpx.Client)."""

from __future__ import annotations

import base64
from typing import Any

TUS = {"Tus-Resumable": "1.0.0"}
UPLOADS = "/api/v1/uploads"


def metadata(**pairs: object) -> str:
    """An Upload-Metadata header of `pairs` (values base64 of their text)."""
    return ",".join(f"{k} {base64.b64encode(str(v).encode()).decode()}" for k, v in pairs.items())


def create(client: Any, length: int, **pairs: object) -> Any:
    headers = {**TUS, "Upload-Length": str(length), "Upload-Metadata": metadata(**pairs)}
    return client.post(UPLOADS, headers=headers)


def patch(client: Any, location: str, offset: int, data: bytes) -> Any:
    headers = {
        **TUS,
        "Upload-Offset": str(offset),
        "Content-Type": "application/offset+octet-stream",
    }
    return client.patch(location, headers=headers, content=data)


def head(client: Any, location: str) -> Any:
    return client.head(location, headers=TUS)


def upload(client: Any, data: bytes, chunk: int = 4096, **pairs: object) -> Any:
    """Create and send `data` in parts of `chunk` bytes; the last PATCH's response."""
    created = create(client, len(data), **pairs)
    assert created.status_code == 201, created.text
    location = created.headers["Location"]
    response = created
    for offset in range(0, len(data), chunk):
        response = patch(client, location, offset, data[offset : offset + chunk])
        if response.status_code != 204:
            return response
    return response
