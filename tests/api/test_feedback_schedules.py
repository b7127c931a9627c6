"""Feedback schedules (issue 24 item 5): set per cohort and subject, stored with each trial when
it is created, retention tests refused too soon; on SQLite and PostgreSQL."""

from __future__ import annotations

from datetime import timedelta

import pytest
from sqlalchemy import func, select

from forceskill.services.progression.schedules import faded_share, shown_incisions
from forceskill.storage.models import AuditEntry, Trial
from forceskill.storage.models_progression import FeedbackKind

COHORT = "/api/v1/progression/cohorts/{}/schedule"
SUBJECT = "/api/v1/progression/subjects/{}/schedule"
TRIAL = "/api/v1/progression/trials/{}/schedule"


def _new_trial(client, subject_id: int, **body):  # type: ignore[no-untyped-def]
    return client.post("/api/v1/trials", json={"subject_id": subject_id, **body})


def _audits(session, action: str) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(
        select(func.count()).select_from(AuditEntry).where(AuditEntry.action == action)
    )


def test_faded_share_falls_a_fifth_per_completed_trial_to_a_floor_of_a_fifth():
    assert [faded_share(k) for k in range(7)] == [1.0, 0.8, 0.6, 0.4, 0.2, 0.2, 0.2]
    # ceil(i * 0.6) for i = 0..10: 0 1 2 2 3 3 4 5 5 6 6 -> shown where it steps up
    assert shown_incisions(FeedbackKind.FADED, 0.6, 10) == [1, 2, 4, 6, 7, 9]
    assert shown_incisions(FeedbackKind.FADED, 0.2, 12) == [1, 6, 11]
    assert shown_incisions(FeedbackKind.FADED, 1.0, 4) == [1, 2, 3, 4]
    for fifths in range(1, 6):  # exactly ceil(n * share) of the first n, for every n
        shown = shown_incisions(FeedbackKind.FADED, fifths / 5, 12)
        assert all(sum(i <= n for i in shown) == -(-n * fifths // 5) for n in range(13))
    assert shown_incisions(FeedbackKind.NONE, None) == []
    assert shown_incisions(FeedbackKind.SUMMARY, None) == []
    assert shown_incisions(FeedbackKind.BANDWIDTH, None, 3) == [1, 2, 3]


def test_a_cohort_reads_the_defaults_until_its_instructor_sets_it_audited(
    as_instructor, as_trainee, world, session
):
    url = COHORT.format(world.cohort.id)
    default = as_trainee.get(url).json()
    assert default | {"updated_at": None} == {
        "cohort_id": world.cohort.id,
        "kind": "continuous",
        "retention_days": 7,
        "set": False,
        "updated_at": None,
    }
    response = as_instructor.put(url, json={"kind": "faded", "retention_days": 10})
    assert response.status_code == 200, response.text
    assert response.json()["kind"] == "faded" and response.json()["set"] is True
    assert as_trainee.get(url).json()["retention_days"] == 10
    assert _audits(session, "set_feedback_schedule") == 1


def test_who_may_set_a_schedule(as_instructor, as_trainee, world, session):
    body = {"kind": "none"}
    assert as_trainee.put(COHORT.format(world.cohort.id), json=body).status_code == 403
    assert as_trainee.put(SUBJECT.format(world.subject.id), json=body).status_code == 403
    # an instructor of another cohort sees neither the cohort nor its subjects
    assert as_instructor.put(COHORT.format(world.other_cohort.id), json=body).status_code == 404
    assert as_instructor.put(SUBJECT.format(world.other_subject.id), json=body).status_code == 404
    assert as_trainee.get(SUBJECT.format(world.other_subject.id)).status_code == 404
    assert _audits(session, "set_feedback_schedule") == 0


@pytest.mark.parametrize(
    "body",
    [
        {"kind": "loud"},
        {"kind": "none", "retention_days": 0},
        {"kind": "none", "retention_days": 366},
        {"kind": "none", "retention_days": "7"},
        {"kind": "none", "retention_days": 7.0},
        {"kind": "none", "extra": 1},
        {},
    ],
)
def test_bad_schedules_are_refused_and_nothing_changes(as_instructor, world, session, body):
    url = COHORT.format(world.cohort.id)
    response = as_instructor.put(url, json=body)
    assert response.status_code == 422, response.text
    assert response.json()["error"]["message"]
    assert as_instructor.get(url).json()["set"] is False
    assert _audits(session, "set_feedback_schedule") == 0


def test_a_subject_override_wins_and_null_removes_it(as_instructor, world):
    as_instructor.put(COHORT.format(world.cohort.id), json={"kind": "bandwidth"})
    url = SUBJECT.format(world.subject.id)
    assert as_instructor.get(url).json() | {"next_faded_share": None} == {
        "subject_id": world.subject.id,
        "override": None,
        "kind": "bandwidth",
        "source": "cohort",
        "retention_days": 7,
        "next_faded_share": None,
    }
    assert as_instructor.put(url, json={"kind": "none"}).json()["source"] == "subject"
    assert as_instructor.get(url).json()["kind"] == "none"
    cleared = as_instructor.put(url, json={"kind": None}).json()
    assert cleared["override"] is None and cleared["kind"] == "bandwidth"
    assert as_instructor.put(url, json={}).status_code == 422  # kind must be sent


def test_a_trial_keeps_the_schedule_in_force_when_it_was_created(as_instructor, as_trainee, world):
    as_instructor.put(SUBJECT.format(world.subject.id), json={"kind": "none"})
    trial = _new_trial(as_trainee, world.subject.id).json()
    as_instructor.put(SUBJECT.format(world.subject.id), json={"kind": None})
    as_instructor.put(COHORT.format(world.cohort.id), json={"kind": "continuous"})
    stored = as_trainee.get(TRIAL.format(trial["id"])).json()
    assert stored["kind"] == "none" and stored["source"] == "subject"
    assert stored["recorded"] is True and stored["shown_incisions"] == []
    # a trial from before schedules reads as what the page gave it then
    old = as_trainee.get(TRIAL.format(world.trial.id)).json()
    assert (old["kind"], old["recorded"], old["source"]) == ("continuous", False, None)
    assert as_trainee.get(TRIAL.format(world.other_trial.id)).status_code == 404


def test_faded_and_bandwidth_trials_store_their_share_and_band(as_instructor, as_trainee, world):
    as_instructor.put(COHORT.format(world.cohort.id), json={"kind": "faded"})
    faded = as_trainee.get(TRIAL.format(_new_trial(as_trainee, world.subject.id).json()["id"]))
    assert faded.json()["faded_share"] == pytest.approx(0.8)  # one completed practice trial
    as_instructor.patch(f"/api/v1/subjects/{world.subject.id}", json={"force_alarm_n": 4.5})
    as_instructor.put(COHORT.format(world.cohort.id), json={"kind": "bandwidth"})
    band = as_trainee.get(TRIAL.format(_new_trial(as_trainee, world.subject.id).json()["id"]))
    assert band.json()["band_n"]["high"] == pytest.approx(4.5)  # the instructor's alarm
    assert band.json()["band_n"]["low"] <= 4.5


def test_a_retention_test_too_soon_is_refused_with_the_reason_and_nothing_is_created(
    as_instructor, as_trainee, world, session
):
    as_instructor.put(COHORT.format(world.cohort.id), json={"kind": "continuous"})
    trials_before = session.scalar(select(func.count()).select_from(Trial))
    response = _new_trial(as_trainee, world.subject.id, retention_test=True)
    assert response.status_code == 409, response.text
    error = response.json()["error"]
    assert error["code"] == "retention_too_soon"
    assert "at least 7 days after the last practice trial" in error["message"]
    assert error["details"]["retention_days"] == 7
    assert session.scalar(select(func.count()).select_from(Trial)) == trials_before
    assert _audits(session, "stamp_feedback_schedule") == 0
    assert _new_trial(as_trainee, world.subject.id, retention_test="yes").status_code == 422

    world.trial.created_at = world.trial.created_at - timedelta(days=8)
    session.commit()
    created = _new_trial(as_trainee, world.subject.id, retention_test=True)
    assert created.status_code == 201, created.text
    stored = as_trainee.get(TRIAL.format(created.json()["id"])).json()
    assert (stored["kind"], stored["source"], stored["retention_test"]) == (
        "none",
        "retention",
        True,
    )


def test_a_retention_test_needs_a_practice_trial_first(as_admin, world, session):
    session.delete(world.other_trial)
    session.commit()
    response = _new_trial(as_admin, world.other_subject.id, retention_test=True)
    assert response.status_code == 409
    assert "has none" in response.json()["error"]["message"]
