"""Issue 25 on a scale-out site: two real `forceskill serve` processes on one PostgreSQL
database with the S3 store (moto's server): a tus upload whose PATCH is cut off on process A
resumes on process B from the offset B reports, and each process serves the one whole video,
with Range. Plain HTTP throughout (httpx, and a raw socket for the cut-off PATCH)."""

from __future__ import annotations

import socket
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import pytest
from tests import factories
from tests import tus_client as tus
from tests.media_clips import make_webm
from tests.s3_server import S3Server, s3_server  # noqa: F401 - the fixture
from tests.scaleout.servers import (
    ServerProcess,
    broker_env,
    postgres_database,
    redis_prefix,
    running,
    seed_site,
)

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(600)]

GUARD_S = 60.0
"""How long the test waits for a condition before failing instead of hanging."""


def _login(base: str, email: str) -> httpx.Client:
    client = httpx.Client(base_url=base, timeout=GUARD_S)
    response = client.post(
        "/api/v1/auth/login", json={"email": email, "password": factories.PASSWORD}
    )
    assert response.status_code == 200, response.text
    client.headers["X-CSRF-Token"] = response.json()["csrf_token"]
    return client


def _cut_off_patch(client: httpx.Client, location: str, data: bytes, sent: int) -> None:
    """A PATCH declaring all of `data` whose connection closes after `sent` bytes."""
    base = urlsplit(str(client.base_url))
    cookies = "; ".join(f"{k}={v}" for k, v in client.cookies.items())
    head = (
        f"PATCH {location} HTTP/1.1\r\nHost: {base.netloc}\r\n"
        f"Tus-Resumable: 1.0.0\r\nUpload-Offset: 0\r\n"
        f"Content-Type: application/offset+octet-stream\r\nContent-Length: {len(data)}\r\n"
        f"Cookie: {cookies}\r\nX-CSRF-Token: {client.headers['X-CSRF-Token']}\r\n\r\n"
    )
    with socket.create_connection((base.hostname, base.port), timeout=GUARD_S) as raw:
        raw.sendall(head.encode() + data[:sent])  # then closed: the body is cut off


def test_an_upload_cut_off_on_one_process_resumes_on_the_other_and_both_serve_it(
    tmp_path: Path, request: pytest.FixtureRequest
):
    s3: S3Server = request.getfixturevalue("s3_server")
    clip = make_webm(tmp_path / "clip.webm", seconds=3.0).read_bytes()
    with redis_prefix() as (_, prefix), postgres_database() as url:
        site = seed_site(url)
        env = broker_env(
            prefix,
            url,
            FORCESKILL_MEDIA_STORE="s3",
            FORCESKILL_MEDIA_S3_BUCKET=s3.new_bucket(),
            FORCESKILL_MEDIA_S3_ENDPOINT_URL=s3.endpoint_url,
        )
        a = ServerProcess(tmp_path / "a.log", env)
        b = ServerProcess(tmp_path / "b.log", env)
        with running([a, b]):
            on_a, on_b = (
                _login(a.url, site.emails["trainee"]),
                _login(b.url, site.emails["trainee"]),
            )
            subject = on_a.get(f"/api/v1/trials/{site.trial_id}").json()["subject_id"]
            consent = on_a.put(
                f"/api/v1/subjects/{subject}/consent", json={"video": True, "research": False}
            )
            assert consent.status_code == 200
            created = tus.create(on_a, len(clip), trial_id=site.trial_id, filetype="video/webm")
            assert created.status_code == 201, created.text
            location = created.headers["Location"]
            _cut_off_patch(on_a, location, clip, len(clip) // 2)
            # resume as a tus client does: HEAD (on the other process), PATCH the rest; a 409
            # means the cut-off PATCH was counted meanwhile, so ask again
            for _ in range(5):
                offset = int(tus.head(on_b, location).headers["Upload-Offset"])
                assert 0 <= offset <= len(clip) // 2  # at most what arrived before the cut
                rest = tus.patch(on_b, location, offset, clip[offset:])
                if rest.status_code != 409:
                    break
            assert rest.status_code == 204, rest.text
            assert rest.headers["Upload-Offset"] == str(len(clip))
            video = on_a.get(f"/api/v1/trials/{site.trial_id}").json()["video"]
            assert video["frame_count"] == 75
            assert video["duration_s"] == pytest.approx(3.0, abs=0.05)
            from_a = on_a.get(video["url"])
            from_b = on_b.get(video["url"])
            assert from_a.status_code == from_b.status_code == 200
            assert from_a.content == from_b.content and len(from_a.content) == video["bytes"]
            part = on_b.get(video["url"], headers={"Range": "bytes=100-199"})
            assert part.status_code == 206 and part.content == from_a.content[100:200]
