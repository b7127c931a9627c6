"""Jobs over REST: long POSTs answer 202 with the job (Location header), asked again they are
the same job, a trial is fitted once, and a job is seen only by those who may see its work."""

from __future__ import annotations

import time

from fastapi.testclient import TestClient
from sqlalchemy import func, select
from tests import factories
from tests.conftest import login_client
from tests.databases import new_migrated_sqlite
from tests.services.jobs_support import DEADLINE_S, finish_job

from forceskill.api.app import create_app
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.settings import Settings
from forceskill.storage.engine import make_engine, make_session_factory, transaction
from forceskill.storage.models import CohortInstructor, ModelFit, Trial
from forceskill.storage.models_jobs import Job


def _fittable_trial(session, client, world) -> int:  # type: ignore[no-untyped-def]
    """A trial of the trainee's subject holding reference trial B's incisions."""
    import_reference(session, None, reference_force_n=10.0)
    session.commit()
    source = session.scalars(select(Trial).where(Trial.label == "B")).one()
    profiles = [incision.force_normalised for incision in source.incisions]
    trial = client.post("/api/v1/trials", json={"subject_id": world.subject.id}).json()
    uploaded = client.put(f"/api/v1/trials/{trial['id']}/incisions", json={"profiles": profiles})
    assert uploaded.status_code == 200, uploaded.text
    return int(trial["id"])


def _fits(session, trial_id: int) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(select(func.count(ModelFit.id)).where(ModelFit.trial_id == trial_id))


def test_a_trial_fit_is_one_job_and_one_fit(app, session, world, as_trainee, as_instructor):
    trial_id = _fittable_trial(session, as_trainee, world)
    url = f"/api/v1/trials/{trial_id}/fit"
    first = as_trainee.post(url)
    assert first.status_code == 202, first.text
    assert first.json()["state"] == "queued" and first.json()["kind"] == "fit.trial"
    assert as_trainee.post(url).json()["id"] == first.json()["id"]
    job = finish_job(app, first)
    assert job["state"] == "succeeded" and job["progress"] == 1.0, job
    assert job["result_url"] == url and job["attempts"] == 1 and job["finished_at"]
    fit = as_trainee.get(url)
    assert fit.status_code == 200, fit.text
    again = finish_job(app, as_instructor.post(url))
    assert again["id"] == job["id"] and again["state"] == "succeeded"
    assert _fits(session, trial_id) == 1
    assert as_trainee.get(url).json()["model_fit_id"] == fit.json()["model_fit_id"]


def test_replacing_the_incisions_drops_the_old_fit_and_fits_the_new_ones(
    app, session, world, as_trainee
):
    trial_id = _fittable_trial(session, as_trainee, world)  # reference trial B's incisions
    url = f"/api/v1/trials/{trial_id}/fit"
    first = finish_job(app, as_trainee.post(url))
    old_fit = as_trainee.get(url).json()
    source = session.scalars(select(Trial).where(Trial.label == "C1")).one()
    profiles = [incision.force_normalised for incision in source.incisions]
    uploaded = as_trainee.put(f"/api/v1/trials/{trial_id}/incisions", json={"profiles": profiles})
    assert uploaded.status_code == 200, uploaded.text
    assert _fits(session, trial_id) == 0  # the fit of the replaced incisions is gone
    assert as_trainee.get(f"/api/v1/trials/{trial_id}/fit-state").json()["state"] == "not_fitted"
    second = finish_job(app, as_trainee.post(url))
    assert second["id"] != first["id"] and second["state"] == "succeeded", second
    new_fit = as_trainee.get(url).json()
    assert _fits(session, trial_id) == 1  # (SQLite may give it the dropped fit's id again)
    assert new_fit["parameters"] != old_fit["parameters"]


def test_a_fit_asked_before_the_incisions_were_replaced_stores_nothing(
    app, session, world, as_trainee
):
    trial_id = _fittable_trial(session, as_trainee, world)
    asked = as_trainee.post(f"/api/v1/trials/{trial_id}/fit")
    source = session.scalars(select(Trial).where(Trial.label == "C1")).one()
    profiles = [incision.force_normalised for incision in source.incisions]
    as_trainee.put(f"/api/v1/trials/{trial_id}/incisions", json={"profiles": profiles})
    job = finish_job(app, asked)
    assert job["state"] == "failed" and "incisions were replaced" in job["error"], job
    assert _fits(session, trial_id) == 0


def test_a_job_is_seen_by_its_subjects_readers_only(app, session, world, as_trainee, as_admin):
    trial_id = _fittable_trial(session, as_trainee, world)
    instructor = login_client(app, world.instructor.email)
    job = instructor.post(f"/api/v1/trials/{trial_id}/fit").json()
    path = f"/api/v1/jobs/{job['id']}"
    for reader in (as_trainee, instructor, as_admin):
        assert reader.get(path).status_code == 200
    other = login_client(app, world.other_trainee.email)
    hidden = other.get(path)
    assert hidden.status_code == 404
    assert hidden.json()["error"]["message"] == f"no job with id {job['id']}"
    assert other.get("/api/v1/jobs/999999").json()["error"] == {
        "code": "not_found",
        "message": "no job with id 999999",
        "details": None,
    }


def test_a_result_is_read_only_once_the_job_succeeded(app, session, world, as_trainee):
    trial_id = _fittable_trial(session, as_trainee, world)
    posted = as_trainee.post(
        f"/api/v1/subjects/{world.subject.id}/fit", json={"trial_ids": [trial_id]}
    )
    assert posted.status_code == 202, posted.text
    result_path = f"/api/v1/jobs/{posted.json()['id']}/result"
    early = as_trainee.get(result_path)
    assert early.status_code == 409 and "queued" in early.json()["error"]["message"]
    job = finish_job(app, posted)
    assert job["state"] == "succeeded" and job["result_url"] == result_path
    pooled = as_trainee.get(result_path).json()
    assert pooled["subject"] == world.subject.code and len(pooled["trials"]) == 1
    assert set(pooled["features"]) >= {"smoothness", "energy"}


def test_a_refused_pooled_fit_makes_no_job(session, world, as_trainee):
    jobs_before = session.scalar(select(func.count(Job.id)))
    strangers = as_trainee.post(
        f"/api/v1/subjects/{world.subject.id}/fit", json={"trial_ids": [world.other_trial.id]}
    )
    assert strangers.status_code == 422 and "not trials of subject" in strangers.text
    hidden = as_trainee.post(
        f"/api/v1/subjects/{world.other_subject.id}/fit", json={"trial_ids": [world.trial.id]}
    )
    assert hidden.status_code == 404
    assert session.scalar(select(func.count(Job.id))) == jobs_before


def test_a_fit_that_cannot_succeed_fails_with_its_reason(app, world, as_trainee):
    trial = as_trainee.post("/api/v1/trials", json={"subject_id": world.subject.id}).json()
    empty = as_trainee.post(f"/api/v1/trials/{trial['id']}/fit")
    assert empty.status_code == 422 and "no incisions" in empty.json()["error"]["message"]
    as_trainee.put(
        f"/api/v1/trials/{trial['id']}/incisions",
        json={"profiles": [[0.1 * k for k in range(130)]]},
    )
    job = finish_job(app, as_trainee.post(f"/api/v1/trials/{trial['id']}/fit"))
    assert job["state"] == "failed" and job["attempts"] == 1
    assert "cannot be fitted" in job["error"]


def test_the_servers_own_worker_runs_a_posted_fit(tmp_path):
    """A real app on its own SQLite file: the lifespan's embedded worker runs the job."""
    url = f"sqlite:///{tmp_path / 'embedded.db'}"
    new_migrated_sqlite(url)
    engine = make_engine(url)
    with transaction(make_session_factory(engine)) as session:
        world = factories.build_world(session)
        import_reference(session, None, reference_force_n=10.0)
        trial_id = session.scalars(select(Trial.id).where(Trial.label == "B")).one()
        cohort_id = session.get_one(Trial, trial_id).subject.cohort_id
        session.add(CohortInstructor(cohort_id=cohort_id, user_id=world.instructor.id))
    engine.dispose()
    app = create_app(Settings(database_url=url, secret_key="k" * 48, job_heartbeat_s=0.5))
    with TestClient(app, raise_server_exceptions=False):
        client = login_client(app, world.instructor.email)
        job = client.post(f"/api/v1/trials/{trial_id}/fit").json()
        deadline = time.monotonic() + DEADLINE_S
        while (state := client.get(f"/api/v1/jobs/{job['id']}").json())["state"] in (
            "queued",
            "running",
        ) and time.monotonic() < deadline:
            time.sleep(0.1)
    assert state["state"] == "succeeded", state
    assert client.get(state["result_url"]).status_code == 200
