"""tus 1.0 uploads of trial videos (issue 25 items 1-3): creation, PATCH in parts, HEAD offset,
wrong offset 409, limits 413 with nothing kept, consent 403, expiry, probe; SQLite and
PostgreSQL, the folder store."""

from __future__ import annotations

import io
from datetime import timedelta
from pathlib import Path

import av
import pytest
from sqlalchemy import func, select
from tests import tus_client as tus
from tests.media_clips import make_webm

from forceskill.services.media import uploads
from forceskill.settings import Settings
from forceskill.storage.base import utcnow
from forceskill.storage.models import AuditEntry
from forceskill.storage.models_media import MediaUpload, TrialVideo

CONSENT = "/api/v1/subjects/{}/consent"
LIMIT = 400_000


@pytest.fixture
def settings(database_url: str, tmp_path: Path) -> Settings:
    return Settings(
        database_url=database_url,
        secret_key="test-secret-key-" + "x" * 32,
        max_upload_bytes=2_000_000,
        login_attempts_per_minute=5,
        media_dir=tmp_path / "media",
        media_max_file_bytes=LIMIT,
        media_quota_bytes=3 * LIMIT,
    )


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    return make_webm(tmp_path_factory.mktemp("clips") / "clip.webm", seconds=2.0).read_bytes()


@pytest.fixture
def consenting(as_trainee, world):  # type: ignore[no-untyped-def]
    url = CONSENT.format(world.subject.id)
    assert as_trainee.put(url, json={"video": True, "research": False}).status_code == 200
    return as_trainee


def _files(settings: Settings) -> list[Path]:
    root = settings.media_folder()
    return sorted(p for p in root.rglob("*") if p.is_file()) if root.exists() else []


def _count(session, model) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(select(func.count()).select_from(model))


def test_options_names_the_version_and_extensions(client):
    response = client.options(tus.UPLOADS)
    assert response.status_code == 204
    assert response.headers["Tus-Version"] == "1.0.0"
    assert response.headers["Tus-Resumable"] == "1.0.0"
    assert "creation" in response.headers["Tus-Extension"]
    assert int(response.headers["Tus-Max-Size"]) == LIMIT


def test_upload_in_parts_with_head_then_the_trial_has_its_video(
    consenting, world, session, settings, clip
):
    created = tus.create(
        consenting,
        len(clip),
        trial_id=world.trial.id,
        filetype="video/webm;codecs=vp8",
        offset_s=1.25,
        sync_error_s=0.02,
    )
    assert created.status_code == 201, created.text
    assert created.headers["Tus-Resumable"] == "1.0.0"
    assert "Upload-Expires" in created.headers
    location = created.headers["Location"]
    assert location.startswith("/api/v1/uploads/")
    half = len(clip) // 2
    first = tus.patch(consenting, location, 0, clip[:half])
    assert first.status_code == 204, first.text
    assert first.headers["Upload-Offset"] == str(half)
    state = tus.head(consenting, location)
    assert state.status_code == 200
    assert state.headers["Upload-Offset"] == str(half)
    assert state.headers["Upload-Length"] == str(len(clip))
    assert state.headers["Cache-Control"] == "no-store"
    wrong = tus.patch(consenting, location, 0, clip[:10])
    assert wrong.status_code == 409 and wrong.json()["error"]["code"] == "offset_mismatch"
    last = tus.patch(consenting, location, half, clip[half:])
    assert last.status_code == 204, last.text
    assert last.headers["Upload-Offset"] == str(len(clip))
    trial = consenting.get(f"/api/v1/trials/{world.trial.id}").json()
    video = trial["video"]
    assert video["content_type"] == "video/webm"
    assert video["duration_s"] == pytest.approx(2.0, abs=0.05)
    assert video["frame_count"] == 50
    assert video["offset_s"] == 1.25 and video["sync_error_s"] == 0.02
    assert video["url"] == f"/api/v1/media/trials/{world.trial.id}/video"
    served = consenting.get(video["url"])
    assert served.status_code == 200 and len(served.content) == video["bytes"]
    assert served.headers["Cache-Control"].startswith("private")
    assert consenting.get(video["poster_url"]).content[:2] == b"\xff\xd8"  # a JPEG
    assert _count(session, MediaUpload) == 0
    assert tus.head(consenting, location).status_code == 404
    files = _files(settings)
    row = session.scalars(select(TrialVideo)).one()
    assert [p.name for p in files if "videos" in p.parts] == [f"{row.sha256}.webm"]
    assert not [p for p in files if "staging" in p.parts]
    assert _count(session, AuditEntry) >= 2


def test_a_video_without_duration_served_to_browsers_is_remuxed_with_one(consenting, world, clip):
    response = tus.upload(consenting, clip, trial_id=world.trial.id, filetype="video/webm")
    assert response.status_code == 204
    served = consenting.get(f"/api/v1/media/trials/{world.trial.id}/video").content
    with av.open(io.BytesIO(served)) as container:
        assert container.duration is not None and container.duration > 0


def test_without_video_consent_an_upload_is_refused_with_the_reason(
    as_trainee, world, session, settings, clip
):
    response = tus.create(as_trainee, len(clip), trial_id=world.trial.id, filetype="video/webm")
    assert response.status_code == 403
    assert response.json()["error"]["code"] == "no_video_consent"
    assert "consent" in response.json()["error"]["message"]
    assert _count(session, MediaUpload) == 0 and _files(settings) == []


def test_consent_withdrawn_mid_upload_refuses_the_next_patch(consenting, world, session, clip):
    created = tus.create(consenting, len(clip), trial_id=world.trial.id, filetype="video/webm")
    location = created.headers["Location"]
    assert tus.patch(consenting, location, 0, clip[:1000]).status_code == 204
    url = CONSENT.format(world.subject.id)
    assert consenting.put(url, json={"video": False, "research": False}).status_code == 200
    assert tus.patch(consenting, location, 1000, clip[1000:]).status_code == 404  # removed
    assert _count(session, MediaUpload) == 0


def test_over_the_file_limit_or_the_quota_is_413_and_nothing_kept(
    consenting, world, session, settings, clip
):
    over = tus.create(consenting, LIMIT + 1, trial_id=world.trial.id, filetype="video/webm")
    assert over.status_code == 413 and over.json()["error"]["code"] == "payload_too_large"
    for _ in range(3):  # three uploads in progress reserve the whole quota
        ok = tus.create(consenting, LIMIT, trial_id=world.trial.id, filetype="video/webm")
        assert ok.status_code == 201
    quota = tus.create(consenting, 1, trial_id=world.trial.id, filetype="video/webm")
    assert quota.status_code == 413 and "quota" in quota.json()["error"]["message"]
    assert _count(session, MediaUpload) == 3 and _files(settings) == []


def test_a_patch_past_the_declared_length_is_413_and_nothing_kept(
    consenting, world, session, settings
):
    created = tus.create(consenting, 100, trial_id=world.trial.id, filetype="video/webm")
    location = created.headers["Location"]
    response = tus.patch(consenting, location, 0, b"x" * 101)
    assert response.status_code == 413
    assert tus.head(consenting, location).headers["Upload-Offset"] == "0"
    assert not [p for p in _files(settings) if "staging" in p.parts]


def test_a_patch_that_is_not_a_tus_body_keeps_the_site_body_limit(consenting, world, settings):
    # Only a tus body (application/offset+octet-stream) is exempt from the site's body limit:
    # a JSON-typed PATCH was exempt too, so the JSON guard in front of the route read it whole
    # into memory, however large, before the route refused its type.
    created = tus.create(consenting, LIMIT, trial_id=world.trial.id, filetype="video/webm")
    headers = {**tus.TUS, "Upload-Offset": "0", "Content-Type": "application/json"}
    body = b"[" + b"0," * settings.max_upload_bytes + b"0]"
    response = consenting.patch(created.headers["Location"], headers=headers, content=body)
    assert response.status_code == 413
    assert response.json()["error"]["code"] == "payload_too_large"
    assert tus.head(consenting, created.headers["Location"]).headers["Upload-Offset"] == "0"


def test_a_file_that_is_not_video_is_refused_and_deleted(consenting, world, session, settings):
    data = b"this is not a video at all " * 200
    response = tus.upload(consenting, data, trial_id=world.trial.id, filetype="video/webm")
    assert response.status_code == 422, response.text
    assert response.json()["error"]["code"] == "not_a_video"
    assert _count(session, MediaUpload) == 0 and _count(session, TrialVideo) == 0
    assert [p for p in _files(settings) if "tmp" not in p.parts] == []
    assert consenting.get(f"/api/v1/trials/{world.trial.id}").json()["video"] is None
    refused = select(func.count()).where(AuditEntry.action == "refuse_upload")
    assert session.scalar(refused) == 1


def test_an_abandoned_upload_is_removed_after_its_expiry(consenting, world, session, settings):
    created = tus.create(consenting, 5000, trial_id=world.trial.id, filetype="video/webm")
    location = created.headers["Location"]
    assert tus.patch(consenting, location, 0, b"y" * 100).status_code == 204
    assert [p for p in _files(settings) if "staging" in p.parts]
    store = consenting.app.state.media_store
    assert uploads.remove_expired(session, store) == 0  # not expired yet
    later = utcnow() + timedelta(seconds=settings.media_upload_expiry_s + 1)
    assert tus.head(consenting, location).status_code == 200
    assert uploads.remove_expired(session, store, later) == 1
    session.commit()
    assert tus.head(consenting, location).status_code == 404
    assert not [p for p in _files(settings) if "staging" in p.parts]


@pytest.mark.parametrize(
    ("headers", "status"),
    [
        ({"Upload-Length": "10"}, 422),  # no trial_id
        ({"Upload-Length": "-1"}, 422),
        ({"Upload-Length": "abc"}, 422),
        ({"Upload-Defer-Length": "1"}, 422),
        ({"Upload-Length": "10", "Upload-Metadata": "trial_id !!!"}, 422),
    ],
)
def test_bad_creation_headers_are_refused(consenting, world, session, headers, status):
    response = consenting.post(tus.UPLOADS, headers={**tus.TUS, **headers})
    assert response.status_code == status, response.text
    assert "error" in response.json()
    assert _count(session, MediaUpload) == 0


def test_bad_metadata_is_refused(consenting, world, session):
    for pairs in (
        {"trial_id": world.trial.id, "filetype": "text/plain"},
        {"trial_id": world.trial.id, "filetype": "video/webm", "offset_s": "nan"},
        {"trial_id": world.trial.id, "filetype": "video/webm", "sync_error_s": "-1"},
        {"trial_id": "1e3", "filetype": "video/webm"},
    ):
        assert tus.create(consenting, 10, **pairs).status_code == 422
    assert _count(session, MediaUpload) == 0


def test_a_request_without_tus_resumable_is_412(consenting, world):
    response = consenting.post(tus.UPLOADS, headers={"Upload-Length": "10"})
    assert response.status_code == 412
    assert response.headers["Tus-Version"] == "1.0.0"


def test_another_trainee_sees_neither_the_upload_nor_the_trial(
    app, consenting, world, session, clip
):
    from tests.conftest import login_client

    created = tus.create(consenting, len(clip), trial_id=world.trial.id, filetype="video/webm")
    location = created.headers["Location"]
    other = login_client(app, world.other_trainee.email)
    assert tus.head(other, location).status_code == 404
    assert tus.patch(other, location, 0, clip[:10]).status_code == 404
    refused = tus.create(other, 10, trial_id=world.trial.id, filetype="video/webm")
    assert refused.status_code == 404


def test_a_patch_with_a_cookie_needs_csrf(consenting, world, clip):
    created = tus.create(consenting, len(clip), trial_id=world.trial.id, filetype="video/webm")
    del consenting.headers["X-CSRF-Token"]
    response = tus.patch(consenting, created.headers["Location"], 0, clip[:10])
    assert response.status_code == 403


def test_a_recording_defers_its_length_to_the_last_patch(consenting, world, session, clip):
    headers = {
        **tus.TUS,
        "Upload-Defer-Length": "1",
        "Upload-Metadata": tus.metadata(trial_id=world.trial.id, filetype="video/webm"),
    }
    created = consenting.post(tus.UPLOADS, headers=headers)
    assert created.status_code == 201, created.text
    location = created.headers["Location"]
    assert tus.head(consenting, location).headers["Upload-Defer-Length"] == "1"
    third = len(clip) // 3
    assert tus.patch(consenting, location, 0, clip[:third]).status_code == 204
    assert tus.patch(consenting, location, third, clip[third : 2 * third]).status_code == 204
    assert consenting.get(f"/api/v1/trials/{world.trial.id}").json()["video"] is None
    last = consenting.patch(
        location,
        headers={
            **tus.TUS,
            "Upload-Offset": str(2 * third),
            "Upload-Length": str(len(clip)),
            "Content-Type": "application/offset+octet-stream",
        },
        content=clip[2 * third :],
    )
    assert last.status_code == 204, last.text
    video = consenting.get(f"/api/v1/trials/{world.trial.id}").json()["video"]
    assert video["frame_count"] == 50


def test_a_deferred_length_cannot_be_less_than_received_nor_change(consenting, world, session):
    headers = {
        **tus.TUS,
        "Upload-Defer-Length": "1",
        "Upload-Metadata": tus.metadata(trial_id=world.trial.id, filetype="video/webm"),
    }
    location = consenting.post(tus.UPLOADS, headers=headers).headers["Location"]
    assert tus.patch(consenting, location, 0, b"a" * 100).status_code == 204

    def declare(length: int, offset: int = 100, body: bytes = b""):  # type: ignore[no-untyped-def]
        return consenting.patch(
            location,
            headers={
                **tus.TUS,
                "Upload-Offset": str(offset),
                "Upload-Length": str(length),
                "Content-Type": "application/offset+octet-stream",
            },
            content=body,
        )

    assert declare(99).status_code == 409
    assert declare(LIMIT + 1).status_code == 413
    assert declare(150, body=b"b" * 10).status_code == 204
    assert tus.head(consenting, location).headers["Upload-Length"] == "150"
    assert declare(160, offset=110).status_code == 409
    assert declare(150, offset=110, body=b"c" * 41).status_code == 413


def test_the_trials_list_shows_the_poster_of_a_trial_with_video(consenting, world, clip):
    assert (
        tus.upload(consenting, clip, trial_id=world.trial.id, filetype="video/webm").status_code
        == 204
    )
    items = consenting.get("/api/v1/trials").json()["items"]
    posters = {item["id"]: item["poster_url"] for item in items}
    assert posters == {world.trial.id: f"/api/v1/media/trials/{world.trial.id}/poster"}
