"""The site's retention policy (issue 27 item 4): set by admins through the API with every
input bounded, applied by the sweep job to trials, raw samples, videos and audit rows, never
to a subject under a legal hold; on SQLite and PostgreSQL."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

import pytest
from sqlalchemy import func, select, update
from tests import factories

from forceskill.instrument.sample_block import block_from_rows, encode_block
from forceskill.services.media import retention
from forceskill.settings import Settings
from forceskill.storage.base import utcnow
from forceskill.storage.models import AuditEntry, Incision, StreamChunk, Trial
from forceskill.storage.models_governance import RetentionPolicy

URL = "/api/v1/retention"
POLICY = {"trials_days": 365, "samples_days": 30, "videos_days": None, "audit_days": 730}


@pytest.fixture
def settings(database_url: str, tmp_path: Path) -> Settings:
    return Settings(
        database_url=database_url,
        secret_key="test-secret-key-" + "x" * 32,
        login_attempts_per_minute=5,
        media_dir=tmp_path / "media",
        video_retention_days=90,
    )


def test_admins_set_the_policy_and_every_input_is_bounded(as_admin, as_instructor, session):
    first = as_admin.get(URL).json()
    assert first["stored"] is False and first["videos_days"] == 90  # the setting, until set
    assert first["trials_days"] is None and first["audit_days"] is None
    assert as_instructor.get(URL).status_code == 403
    assert as_instructor.put(URL, json=POLICY).status_code == 403
    partial = {k: v for k, v in POLICY.items() if k != "audit_days"}
    for bad in ({**POLICY, "trials_days": 0}, {**POLICY, "audit_days": 36_501},
                {**POLICY, "samples_days": "30"}, {**POLICY, "videos_days": True},
                {**POLICY, "samples_days": 1.5}, partial, {**POLICY, "other_days": 3}):  # fmt: skip
        refused = as_admin.put(URL, json=bad)
        assert refused.status_code == 422, bad
        assert "error" in refused.json()
    assert session.scalar(select(func.count()).select_from(RetentionPolicy)) == 0
    stored = as_admin.put(URL, json=POLICY).json()
    assert stored["stored"] is True and stored["videos_days"] is None  # null: videos kept
    assert {k: stored[k] for k in POLICY} == POLICY
    assert as_admin.get(URL).json() == stored
    row = session.scalars(select(AuditEntry).where(AuditEntry.action == "set_retention")).one()
    assert row.details["old"]["videos_days"] == 90 and row.details["new"] == POLICY


def test_the_sweep_applies_the_policy_and_spares_held_subjects(
    app, as_admin, world, session, session_factory, settings
):
    now = utcnow()
    old, recent = now - timedelta(days=400), now - timedelta(days=40)
    live = factories.recording_trial(session, world.subject.id)
    newer = factories.trial(session, world.subject, 3)
    for trial in (world.trial, world.other_trial, newer, live):
        block = encode_block(block_from_rows([[0, 0, 100, 200, 0]]))
        session.add(StreamChunk(trial_id=trial.id, stream_id=f"s{trial.id}", first_seq=0,
                                last_seq=0, n_samples=1, block=block))  # fmt: skip
    session.execute(update(Trial).values(created_at=old))
    session.execute(update(Trial).where(Trial.id == newer.id).values(created_at=recent))
    session.add_all([
        AuditEntry(at=now - timedelta(days=800), action="login", entity="user", details={}),
        AuditEntry(at=now - timedelta(days=800), action="update", entity="subject",
                   entity_id=world.other_subject.id, details={}),
        AuditEntry(at=now - timedelta(days=10), action="login", entity="user", details={}),
    ])  # fmt: skip
    session.commit()
    held = world.other_subject.id, world.other_trial.id
    gone = world.trial.id
    assert as_admin.put(f"/api/v1/subjects/{held[0]}/legal-hold", json={"reason": "audit"}).json()[
        "held"
    ]
    assert as_admin.put(URL, json=POLICY).status_code == 200

    done = retention.sweep(session_factory, app.state.media_store, settings, now)
    assert done["trials_deleted"] == 1  # world.trial: old, not held, not recording
    assert done["sample_chunks_deleted"] == 1  # the newer trial's (40 days > 30)
    assert done["audit_rows_deleted"] == 1  # the held subject's old row stays
    session.expire_all()
    remaining = set(session.scalars(select(Trial.id)))
    assert gone not in remaining and {held[1], newer.id, live.id} <= remaining
    assert session.scalar(select(func.count()).where(Incision.trial_id == gone)) == 0
    chunks = set(session.scalars(select(StreamChunk.trial_id)))
    assert chunks == {held[1], live.id}  # the held subject's and the recording trial's
    kept = session.scalars(select(AuditEntry).where(AuditEntry.entity_id == held[0])).all()
    assert any(row.action == "update" for row in kept)
    actions = {row.action for row in session.scalars(select(AuditEntry))}
    assert {"retention_delete_trials", "retention_delete_samples",
            "retention_delete_audit"} <= actions  # fmt: skip
    again = retention.sweep(session_factory, app.state.media_store, settings, now)
    assert again["trials_deleted"] == again["sample_chunks_deleted"] == 0
