"""The force model over REST on the reference cohort: fits, features, predictions, analytics."""

from __future__ import annotations

import pytest
from sqlalchemy import select
from tests.services.jobs_support import finish_job

from forceskill.services.assessment.fitting import fit_unfitted
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.storage.models import CohortInstructor, Trial


@pytest.fixture
def reference(session, world):  # type: ignore[no-untyped-def]
    summary = import_reference(session, None, reference_force_n=10.0)
    session.add(CohortInstructor(cohort_id=summary.cohort_id, user_id=world.instructor.id))
    fit_unfitted(session)  # GETs read stored fits, they never fit
    session.commit()
    return {t.label: t for t in session.scalars(select(Trial))}


def test_trial_fit_is_stored_and_stable(as_instructor, reference, app):
    trial = reference["B"]
    first = as_instructor.get(f"/api/v1/trials/{trial.id}/fit")
    assert first.status_code == 200, first.text
    body = first.json()
    assert body["n_starts"] >= 8
    assert set(body["features"]) == {
        "abruptness", "smoothness", "energy", "confidence", "amplitude", "consistency",
    }  # fmt: skip
    assert body["parameters"]["v_L"] < body["parameters"]["v_U"]
    again = as_instructor.get(f"/api/v1/trials/{trial.id}/fit").json()
    assert again["model_fit_id"] == body["model_fit_id"]
    job = finish_job(app, as_instructor.post(f"/api/v1/trials/{trial.id}/fit"))
    assert job["state"] == "succeeded" and job["result_url"] == f"/api/v1/trials/{trial.id}/fit"
    refit = as_instructor.get(job["result_url"]).json()
    assert refit["model_fit_id"] == body["model_fit_id"]  # fitted once per reference
    assert as_instructor.get(f"/api/v1/trials/{trial.id}").json()["status"] == "fitted"


def test_predictions_are_one_answer_per_expert_with_interval_and_baseline(as_instructor, reference):
    response = as_instructor.get(f"/api/v1/trials/{reference['F'].id}/predictions")
    predictions = response.json()["predictions"]
    assert set(predictions) == {"A", "B", "C", "D", "consensus"}
    for target, answer in predictions.items():
        assert 0 <= answer["low"] <= answer["score"] <= answer["high"] <= 3, target
        assert answer["loo_mae"] >= 0 and answer["baseline_mae"] > 0
        assert answer["beats_baseline"] == (answer["loo_mae"] < answer["baseline_mae"])
        assert (answer["statement"] is None) == answer["beats_baseline"]
        assert all(d["loo_mae"] >= 0 for d in answer["details"])


def test_synthetic_profiles_have_requested_shape(as_instructor, reference):
    response = as_instructor.get(f"/api/v1/trials/{reference['E'].id}/synthetic?n=5&seed=3")
    body = response.json()
    assert len(body["force"]) == 5
    assert body["unit"] == "normalised"
    again = as_instructor.get(f"/api/v1/trials/{reference['E'].id}/synthetic?n=5&seed=3").json()
    assert again["force"] == body["force"]


def test_cohort_analytics_cover_every_visible_trial(as_instructor, reference):
    cohort_id = reference["A1"].subject.cohort_id
    response = as_instructor.get(f"/api/v1/analytics/cohort?cohort_id={cohort_id}")
    assert response.status_code == 200, response.text
    body = response.json()
    assert len(body["points"]) == 18
    assert body["agreement"]["n_trials"] == 15
    icc2 = next(f for f in body["agreement"]["icc"] if f["form"] == "ICC2")
    assert 0.3 < icc2["icc"] < 0.6
    assert set(body["correlations"]) == {"A", "B", "C", "D"}


def test_trial_with_one_incision_gets_a_clear_error(as_trainee, world, app):
    trial = as_trainee.post("/api/v1/trials", json={"subject_id": world.subject.id}).json()
    as_trainee.put(
        f"/api/v1/trials/{trial['id']}/incisions",
        json={"profiles": [[0.1 * k for k in range(130)]]},
    )
    read = as_trainee.get(f"/api/v1/trials/{trial['id']}/fit")
    assert read.status_code == 409, read.text  # a GET reads the stored fit, it never fits
    assert read.json()["error"]["code"] == "fit_needed"
    job = finish_job(app, as_trainee.post(f"/api/v1/trials/{trial['id']}/fit"))
    assert job["state"] == "failed"
    assert "incision" in job["error"]


def test_trainee_cannot_read_another_subjects_fit(as_trainee, world):
    assert as_trainee.get(f"/api/v1/trials/{world.other_trial.id}/fit").status_code == 404


def test_incision_feedback_places_incisions_on_the_reference(as_instructor, reference, world):
    rows = as_instructor.get(f"/api/v1/trials/{reference['B'].id}/incisions/feedback").json()
    assert len(rows) == 12
    assert all(0 <= r["steadiness_percentile"] <= 100 for r in rows)
    assert all(r["peak_n"] is None for r in rows)  # the reference is uncalibrated
    steady = [0.0] + [2.0] * 100 + [0.0]
    jerky = [0.0] + [2.0 + (3.0 if k % 2 else -1.5) for k in range(100)] + [0.0]
    trial = as_instructor.post("/api/v1/trials", json={"subject_id": world.subject.id}).json()
    as_instructor.put(f"/api/v1/trials/{trial['id']}/incisions", json={"profiles": [steady, jerky]})
    mine = as_instructor.get(f"/api/v1/trials/{trial['id']}/incisions/feedback").json()
    assert mine[0]["peak_n"] == 2.0
    assert mine[0]["steadiness_percentile"] > mine[1]["steadiness_percentile"]


def test_only_instructors_set_the_force_alarm(as_instructor, as_trainee, world):
    url = f"/api/v1/subjects/{world.subject.id}"
    assert as_trainee.patch(url, json={"force_alarm_n": 3.0}).status_code == 403
    response = as_instructor.patch(url, json={"force_alarm_n": 3.5})
    assert response.status_code == 200
    assert as_trainee.get(url).json()["force_alarm_n"] == 3.5
    assert as_instructor.patch(url, json={"force_alarm_n": -1}).status_code == 422
