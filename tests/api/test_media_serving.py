"""Serving trial videos (issue 25 items 4-5): HTTP Range (206, Content-Range, 416), the trial's
access rules (another trainee 404, scopes), Cache-Control private; withdrawing video consent
removes the bytes from the folder store and from a real S3 server."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import func, select
from tests import tus_client as tus
from tests.conftest import login_client
from tests.media_clips import make_webm
from tests.s3_server import S3Server, s3_server  # noqa: F401 - the fixture

from forceskill.services.accounts import users
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.settings import Settings
from forceskill.storage.models import AuditEntry, UserRole
from forceskill.storage.models_media import TrialVideo

CONSENT = "/api/v1/subjects/{}/consent"
VIDEO = "/api/v1/media/trials/{}/video"


@pytest.fixture(params=["folder", "s3"])
def settings(request: pytest.FixtureRequest, database_url: str, tmp_path: Path) -> Settings:
    common = {
        "database_url": database_url,
        "secret_key": "test-secret-key-" + "x" * 32,
        "login_attempts_per_minute": 5,
    }
    if request.param == "folder":
        return Settings(**common, media_dir=tmp_path / "media")
    server: S3Server = request.getfixturevalue("s3_server")
    return Settings(
        **common,
        media_store="s3",
        media_s3_bucket=server.new_bucket(),
        media_s3_endpoint_url=server.endpoint_url,
    )


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    return make_webm(tmp_path_factory.mktemp("clips") / "clip.webm", seconds=1.0).read_bytes()


@pytest.fixture
def uploaded(as_trainee, world, clip):  # type: ignore[no-untyped-def]
    """The trainee consents and uploads a video for their trial; the stored bytes."""
    url = CONSENT.format(world.subject.id)
    assert as_trainee.put(url, json={"video": True, "research": True}).status_code == 200
    response = tus.upload(as_trainee, clip, trial_id=world.trial.id, filetype="video/webm")
    assert response.status_code == 204, response.text
    served = as_trainee.get(VIDEO.format(world.trial.id))
    assert served.status_code == 200
    return served.content


def test_ranges_are_206_with_content_range_and_416_past_the_end(as_trainee, world, uploaded):
    size, url = len(uploaded), VIDEO.format(world.trial.id)
    whole = as_trainee.get(url)
    assert whole.headers["Accept-Ranges"] == "bytes"
    assert whole.headers["Content-Type"] == "video/webm"
    assert whole.headers["Cache-Control"].startswith("private")
    for header, (start, end) in {
        "bytes=0-99": (0, 99),
        "bytes=100-": (100, size - 1),
        "bytes=-50": (size - 50, size - 1),
        f"bytes=10-{size + 1000}": (10, size - 1),
    }.items():
        part = as_trainee.get(url, headers={"Range": header})
        assert part.status_code == 206, header
        assert part.headers["Content-Range"] == f"bytes {start}-{end}/{size}"
        assert part.content == uploaded[start : end + 1]
        assert part.headers["Content-Length"] == str(end - start + 1)
    for header in (f"bytes={size}-", f"bytes={size + 5}-{size + 9}", "bytes=-0", "bytes=9-3"):
        refused = as_trainee.get(url, headers={"Range": header})
        assert refused.status_code == 416, header
        assert refused.headers["Content-Range"] == f"bytes */{size}"
        assert refused.json()["error"]["code"] == "range_not_satisfiable"
    ignored = as_trainee.get(url, headers={"Range": "bytes=0-1,5-9"})  # several: the whole
    assert ignored.status_code == 200 and ignored.content == uploaded


def test_the_same_access_as_the_trial(app, as_instructor, world, session, uploaded):
    url = VIDEO.format(world.trial.id)
    assert as_instructor.get(url).content == uploaded  # the trial's cohort instructor
    other = login_client(app, world.other_trainee.email)
    assert other.get(url).status_code == 404
    assert other.get(f"/api/v1/media/trials/{world.trial.id}/poster").status_code == 404
    # the other trainee's own trial has no video: 404 too
    assert other.get(VIDEO.format(world.other_trial.id)).status_code == 404
    anonymous = login_client(app, world.trainee.email)
    anonymous.cookies.clear()
    assert anonymous.get(url).status_code == 401


def test_a_token_needs_the_read_scope(app, client, world, session, uploaded):
    url = VIDEO.format(world.trial.id)
    secret = app.state.secret_key
    trainee = Principal(user=world.trainee, scopes=ROLE_SCOPES[UserRole.TRAINEE], via="session")
    robot_only = users.create_token(session, secret, trainee, name="i", scopes=["ingest"]).token
    readable = users.create_token(session, secret, trainee, name="r", scopes=["read"]).token
    session.commit()
    refused = client.get(url, headers={"Authorization": f"Bearer {robot_only}"})
    assert refused.status_code == 403
    assert client.get(url, headers={"Authorization": f"Bearer {readable}"}).content == uploaded
    assert client.get(url + f"?token={readable}").status_code == 401  # never from a URL


def _stored(app, settings: Settings) -> set[str]:  # type: ignore[no-untyped-def]
    """Every key under videos/ and posters/ in the store, listed the backend's own way."""
    if settings.media_store == "folder":
        root = settings.media_folder()
        return {
            p.relative_to(root).as_posix()
            for p in root.rglob("*")
            if p.is_file() and p.relative_to(root).parts[0] in ("videos", "posters")
        }
    store = app.state.media_store
    pages = store.client.get_paginator("list_objects_v2").paginate(Bucket=store.bucket)
    keys = {item["Key"] for page in pages for item in page.get("Contents", [])}
    return {k.removeprefix(store.prefix) for k in keys if "/staging/" not in k}


def test_withdrawing_video_consent_deletes_the_bytes_audited(
    app, as_trainee, world, session, settings, uploaded, clip
):
    row = session.scalars(select(TrialVideo)).one()
    assert _stored(app, settings) == {row.key, row.poster_key}
    pending = tus.create(as_trainee, len(clip), trial_id=world.trial.id, filetype="video/webm")
    assert tus.patch(as_trainee, pending.headers["Location"], 0, clip[:500]).status_code == 204
    url = CONSENT.format(world.subject.id)
    response = as_trainee.put(url, json={"video": False, "research": True})
    assert response.status_code == 200
    assert _stored(app, settings) == set()
    assert app.state.media_store.staged_uploads() == set()
    assert session.scalar(select(func.count()).select_from(TrialVideo)) == 0
    assert as_trainee.get(f"/api/v1/trials/{world.trial.id}").json()["video"] is None
    assert as_trainee.get(VIDEO.format(world.trial.id)).status_code == 404
    audit = session.scalars(select(AuditEntry).where(AuditEntry.action == "delete_videos")).one()
    assert audit.details["videos"] == 1 and audit.details["uploads"] == 1
    assert audit.details["reason"] == "video_consent_withdrawn"
    assert sorted(audit.details["keys"]) == sorted([row.key, row.poster_key])
