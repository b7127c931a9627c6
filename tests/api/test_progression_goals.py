"""A trainee's goal before a trial and their self-assessment after it (issue 24 item 6): only
their own trial, a goal only while it records, a rating only once it has been recorded, audited;
the subject report puts self against model against raters. On SQLite and PostgreSQL."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select

from forceskill import reference_data
from forceskill.services.assessment import fitting
from forceskill.storage.models import AuditEntry, Rating, Trial
from forceskill.storage.models_criteria import TrialGoal

GOAL = "/api/v1/progression/trials/{}/goal"
SELF = "/api/v1/progression/trials/{}/self-assessment"


@pytest.fixture
def active_reference(session, world):  # type: ignore[no-untyped-def]
    fitting.build_reference_model(session, None)
    session.commit()


def _audits(session, action: str) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(
        select(func.count()).select_from(AuditEntry).where(AuditEntry.action == action)
    )


def _recording(client, subject_id: int) -> int:  # type: ignore[no-untyped-def]
    created = client.post("/api/v1/trials", json={"subject_id": subject_id})
    assert created.status_code == 201, created.text
    return created.json()["id"]


def _record(client, session, trial_id: int) -> None:  # type: ignore[no-untyped-def]
    """Upload reference trial E's profiles (10 N reference: peak 4.3-5.75 N) and fit it."""
    trial = next(t for t in reference_data.load_trials() if t.label == "E")
    profiles = [[10.0 * f for f in p] for p in trial.profiles]
    body = {"unit": "newton", "sample_rate_hz": 30.0, "profiles": profiles}
    assert client.put(f"/api/v1/trials/{trial_id}/incisions", json=body).status_code == 200
    fitting.fit_trial(session, session.get_one(Trial, trial_id))
    session.commit()


def test_a_goal_before_the_trial_and_a_self_rating_after_it_against_model_and_raters(
    as_trainee, as_instructor, world, session, active_reference
):
    trial_id = _recording(as_trainee, world.subject.id)
    goal = {"text": "Steady strokes", "metric": "peak_force", "comparison": "below", "value": 3.0}
    assert as_trainee.put(SELF.format(trial_id), json={"score": 2}).status_code == 409  # too soon
    response = as_trainee.put(GOAL.format(trial_id), json=goal)
    assert response.status_code == 200, response.text
    assert response.json()["goal"]["met"] is None  # not recorded yet
    _record(as_trainee, session, trial_id)
    assert as_trainee.put(GOAL.format(trial_id), json=goal).status_code == 409  # too late
    rated = as_trainee.put(SELF.format(trial_id), json={"score": 3, "comment": "felt good"})
    assert rated.status_code == 200, rated.text
    read = as_instructor.get(GOAL.format(trial_id)).json()
    assert read["goal"]["met"] is False and read["goal"]["unit"] == "N"
    assert (
        read["goal"]["judged"].startswith("peak force ")
        and "below 3 N asked" in read["goal"]["judged"]
    )
    assert read["self_assessment"]["score"] == 3
    session.add(Rating(expert_id=world.expert.id, trial_id=trial_id, score=1.0))
    session.commit()
    report = as_trainee.get(f"/api/v1/progression/subjects/{world.subject.id}").json()
    row = next(r for r in report["self_assessment"] if r["trial_id"] == trial_id)
    assert (row["self_assessment"]["score"], row["raters_mean"], row["raters_n"]) == (3, 1.0, 1)
    assert row["model_score"] == pytest.approx(2.25)
    figure = report["figures"]["self_assessment"]
    assert [t["name"] for t in figure["data"]] == [
        "self-assessment", "model (predicted consensus)", "raters (mean)",
    ]  # fmt: skip
    assert figure["layout"]["yaxis"]["title"]["text"] == "score (points, 0-3)"
    assert _audits(session, "set_trial_goal") == 1 and _audits(session, "self_assess_trial") == 1


def test_only_the_trainee_who_cuts_sets_a_goal(as_trainee, as_instructor, world, session):
    trial_id = _recording(as_instructor, world.subject.id)
    assert as_instructor.put(GOAL.format(trial_id), json={"text": "x"}).status_code == 403
    assert as_trainee.put(GOAL.format(world.other_trial.id), json={"text": "x"}).status_code == 404
    assert session.scalar(select(func.count()).select_from(TrialGoal)) == 0


@pytest.mark.parametrize(
    "body",
    [
        {},  # neither a sentence nor a target
        {"text": "x" * 201},
        {"text": "bell\u0007"},
        {"metric": "peak_force", "value": 3.0},  # no comparison
        {"metric": "charm", "comparison": "below", "value": 3.0},
        {"metric": "peak_force", "comparison": "below", "value": 0},
        {"metric": "peak_force", "comparison": "below", "value": "3"},
    ],
)
def test_a_bad_goal_is_refused_and_changes_nothing(as_trainee, world, session, body):
    trial_id = _recording(as_trainee, world.subject.id)
    response = as_trainee.put(GOAL.format(trial_id), json=body)
    assert response.status_code == 422, response.text
    assert session.scalar(select(func.count()).select_from(TrialGoal)) == 0
    assert _audits(session, "set_trial_goal") == 0


@pytest.mark.parametrize(
    "body", [{"score": 4}, {"score": -1}, {"score": 2.5}, {"score": 2, "comment": "c" * 2001}]
)
def test_a_bad_self_assessment_is_refused(as_trainee, world, session, body):
    response = as_trainee.put(SELF.format(world.trial.id), json=body)
    assert response.status_code == 422, response.text
    assert session.scalar(select(func.count()).select_from(TrialGoal)) == 0
