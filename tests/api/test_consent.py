"""Consent (issue 25 item 5): per subject, video and research separately, who and when; audited;
the same access as the subject; on SQLite and PostgreSQL."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select

from forceskill.services.consent.consent import consent_of
from forceskill.storage.models import AuditEntry

CONSENT = "/api/v1/subjects/{}/consent"


def _audits(session, action: str) -> int:  # type: ignore[no-untyped-def]
    stmt = select(func.count()).select_from(AuditEntry).where(AuditEntry.action == action)
    return session.scalar(stmt)


def test_consent_reads_none_until_recorded_then_who_and_when(as_trainee, world, session):
    url = CONSENT.format(world.subject.id)
    first = as_trainee.get(url)
    assert first.status_code == 200, first.text
    assert first.json() == {
        "subject_id": world.subject.id,
        "video": False,
        "research": False,
        "recorded_by_id": None,
        "recorded_by_email": None,
        "recorded_at": None,
    }
    response = as_trainee.put(url, json={"video": True, "research": False})
    assert response.status_code == 200, response.text
    body = response.json()
    assert (body["video"], body["research"]) == (True, False)
    assert body["recorded_by_id"] == world.trainee.id
    assert body["recorded_by_email"] == world.trainee.email
    assert body["recorded_at"] is not None
    assert as_trainee.get(url).json() == body
    assert _audits(session, "set_consent") == 1
    stored = consent_of(session, world.subject.id)
    assert stored.video and not stored.research


def test_an_instructor_records_consent_for_their_cohort_only(as_instructor, world, session):
    url = CONSENT.format(world.subject.id)
    ok = as_instructor.put(url, json={"video": False, "research": True})
    assert ok.status_code == 200 and ok.json()["recorded_by_id"] == world.instructor.id
    other = CONSENT.format(world.other_subject.id)
    assert as_instructor.put(other, json={"video": True, "research": True}).status_code == 404
    assert as_instructor.get(other).status_code == 404
    assert not consent_of(session, world.other_subject.id).video


def test_another_trainee_neither_reads_nor_sets_consent(as_trainee, world, session):
    url = CONSENT.format(world.other_subject.id)
    assert as_trainee.get(url).status_code == 404
    assert as_trainee.put(url, json={"video": True, "research": True}).status_code == 404
    assert as_trainee.get(CONSENT.format(987654)).status_code == 404
    assert _audits(session, "set_consent") == 0


@pytest.mark.parametrize(
    "body",
    [
        {"video": "true", "research": False},
        {"video": 1, "research": False},
        {"video": True},
        {"video": True, "research": False, "extra": 1},
    ],
)
def test_consent_must_be_two_booleans(as_trainee, world, session, body):
    response = as_trainee.put(CONSENT.format(world.subject.id), json=body)
    assert response.status_code == 422, response.text
    assert "error" in response.json()
    assert _audits(session, "set_consent") == 0


def test_consent_needs_csrf_with_a_cookie(as_trainee, world):
    del as_trainee.headers["X-CSRF-Token"]
    url = CONSENT.format(world.subject.id)
    response = as_trainee.put(url, json={"video": True, "research": True})
    assert response.status_code == 403
