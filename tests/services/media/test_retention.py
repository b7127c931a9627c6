"""The media sweep (issue 25 item 5): videos past the site's retention deleted with their
bytes, audited; expired uploads and orphaned staged parts removed; run as a job."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

import pytest
from sqlalchemy import func, select, update
from tests import tus_client as tus
from tests.media_clips import make_webm

from forceskill.services.jobs.registry import handler_for
from forceskill.services.media import retention
from forceskill.settings import Settings
from forceskill.storage.base import utcnow
from forceskill.storage.models import AuditEntry, Trial
from forceskill.storage.models_jobs import Job
from forceskill.storage.models_media import TrialVideo


@pytest.fixture
def settings(database_url: str, tmp_path: Path) -> Settings:
    return Settings(
        database_url=database_url,
        secret_key="test-secret-key-" + "x" * 32,
        login_attempts_per_minute=5,
        media_dir=tmp_path / "media",
        video_retention_days=30,
    )


@pytest.fixture
def with_video(as_trainee, world, tmp_path):  # type: ignore[no-untyped-def]
    url = f"/api/v1/subjects/{world.subject.id}/consent"
    assert as_trainee.put(url, json={"video": True, "research": False}).status_code == 200
    clip = make_webm(tmp_path / "clip.webm", seconds=1.0).read_bytes()
    response = tus.upload(as_trainee, clip, trial_id=world.trial.id, filetype="video/webm")
    assert response.status_code == 204
    return as_trainee


def _videos(settings: Settings) -> list[Path]:
    root = settings.media_folder() / "videos"
    return [p for p in root.rglob("*") if p.is_file()] if root.exists() else []


def test_a_video_is_deleted_its_retention_days_after_its_trial(
    app, with_video, world, session, session_factory, settings
):
    store = app.state.media_store
    now = utcnow()
    kept = retention.sweep(session_factory, store, settings, now)
    assert kept["videos_deleted"] == 0 and len(_videos(settings)) == 1
    session.execute(
        update(Trial).where(Trial.id == world.trial.id).values(created_at=now - timedelta(days=30))
    )
    session.commit()
    done = retention.sweep(session_factory, store, settings, now)
    assert done["videos_deleted"] == 1
    assert _videos(settings) == []
    assert session.scalar(select(func.count()).select_from(TrialVideo)) == 0
    audit = session.scalars(select(AuditEntry).where(AuditEntry.action == "delete_videos")).one()
    assert audit.details["reason"] == "retention_period"
    assert audit.entity_id == world.subject.id and audit.user_id is None


def test_no_retention_setting_keeps_videos(app, with_video, world, session, session_factory):
    forever = Settings(secret_key="k" * 40, media_dir=app.state.settings.media_dir)
    session.execute(update(Trial).values(created_at=utcnow() - timedelta(days=3650)))
    session.commit()
    swept = retention.sweep(session_factory, app.state.media_store, forever, utcnow())
    assert swept["videos_deleted"] == 0


def test_expired_uploads_and_orphaned_parts_are_swept(
    app, with_video, world, session, session_factory, settings
):
    store = app.state.media_store
    created = tus.create(with_video, 1000, trial_id=world.trial.id, filetype="video/webm")
    assert tus.patch(with_video, created.headers["Location"], 0, b"z" * 10).status_code == 204
    orphan = store.scratch_dir() / "orphan"
    orphan.write_bytes(b"left behind")
    store.stage("0" * 32, "0000000000000000-x", orphan)
    later = utcnow() + timedelta(seconds=settings.media_upload_expiry_s + 1)
    swept = retention.sweep(session_factory, store, settings, later)
    # the expired upload's parts go with its row; the orphan (no row) is dropped on its own
    assert swept["uploads_expired"] == 1 and swept["orphans_dropped"] == 1
    assert store.staged_uploads() == set()


def test_the_sweep_is_a_job_submitted_once_per_period(as_admin, as_trainee, session):
    assert handler_for(retention.MEDIA_SWEEP) is retention.run_sweep
    now = utcnow()
    first = retention.submit_sweep(session, now)
    again = retention.submit_sweep(session, now)
    assert first.id == again.id
    response = as_admin.post("/api/v1/media/sweep")
    assert response.status_code == 202 and response.headers["Location"].startswith("/api/v1/jobs/")
    assert as_trainee.post("/api/v1/media/sweep").status_code == 403
    kinds = session.scalars(select(Job.kind).where(Job.kind == retention.MEDIA_SWEEP)).all()
    assert len(kinds) == 2


def test_videos_no_row_refers_to_are_dropped_once_old(
    app, with_video, world, session, session_factory, settings
):
    store = app.state.media_store
    row = session.scalars(select(TrialVideo)).one()
    stray = store.scratch_dir() / "stray"
    stray.write_bytes(b"a deleted trial's video")
    store.put("videos/ff/" + "f" * 64 + ".webm", stray, "video/webm")
    now = utcnow()
    assert retention.sweep(session_factory, store, settings, now)["objects_dropped"] == 0  # new
    later = now + timedelta(seconds=retention.ORPHAN_AGE_S + 1)
    assert retention.sweep(session_factory, store, settings, later)["objects_dropped"] == 1
    assert store.size("videos/ff/" + "f" * 64 + ".webm") is None
    assert store.size(row.key) is not None and store.size(row.poster_key) is not None
