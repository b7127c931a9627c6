"""Reference versions over REST: admins only, bounded inputs, 202 jobs, refusals change nothing."""

from __future__ import annotations

from sqlalchemy import func, select

from forceskill.services.assessment import fitting
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.storage.models import ReferenceModel, ReferenceReanalysis
from forceskill.storage.models_jobs import Job

BUILDS = "/api/v1/references/builds"


def count(session, model) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(select(func.count()).select_from(model))


def test_an_admin_queues_a_build_and_lists_and_activates_versions(session, as_admin):
    cohort_id = import_reference(session, None, reference_force_n=10.0).cohort_id
    shipped = fitting.active_reference(session)
    response = as_admin.post(BUILDS, json={"name": " Site v1 ", "cohort_ids": [cohort_id]})
    assert response.status_code == 202, response.text
    job = response.json()
    assert job["kind"] == "reference.build" and job["state"] == "queued"
    assert response.headers["location"] == f"/api/v1/jobs/{job['id']}"
    assert session.get_one(Job, job["id"]).params["name"] == "Site v1"
    listed = as_admin.get("/api/v1/references").json()
    assert [(v["id"], v["name"], v["is_active"]) for v in listed] == [
        (shipped.id, fitting.SHIPPED_NAME, True)
    ]
    detail = as_admin.get(f"/api/v1/references/{shipped.id}").json()
    assert len(detail["labels"]) == 18 and "consensus" in detail["assessment"]
    activated = as_admin.post(f"/api/v1/references/{shipped.id}/activate")
    assert activated.status_code == 200 and activated.json()["is_active"] is True


def test_bad_builds_are_refused_with_nothing_changed(session, world, as_admin, as_instructor):
    before = count(session, Job)
    too_small = as_admin.post(BUILDS, json={"name": "Small", "cohort_ids": [world.cohort.id]})
    assert too_small.status_code == 422
    assert "at least 8 rated trials" in too_small.json()["error"]["message"]
    for body in (
        {"name": "   ", "cohort_ids": [world.cohort.id]},
        {"name": "x" * 121, "cohort_ids": [world.cohort.id]},
        {"name": "Many", "cohort_ids": list(range(1, 22))},
        {"name": "None", "cohort_ids": []},
        {"name": "Extra", "cohort_ids": [world.cohort.id], "force": True},
    ):
        assert as_admin.post(BUILDS, json=body).status_code == 422, body
    absent = as_admin.post(BUILDS, json={"name": "Absent", "cohort_ids": [999999]})
    assert absent.status_code == 404
    instructor = as_instructor.post(BUILDS, json={"name": "Mine", "cohort_ids": [world.cohort.id]})
    assert instructor.status_code == 403
    assert as_instructor.get("/api/v1/references").status_code == 403
    assert as_admin.post("/api/v1/references/999999/activate").status_code == 404
    assert count(session, Job) == before


def test_a_reanalysis_batch_targets_the_active_version_only(session, as_admin):
    import_reference(session, None, reference_force_n=10.0)
    shipped = fitting.active_reference(session)
    other = ReferenceModel(
        version="reference-other", settings={}, data={}, code_version="test", name="Other"
    )
    session.add(other)
    session.flush()
    refused = as_admin.post("/api/v1/references/reanalyses", json={"reference_id": other.id})
    assert refused.status_code == 409 and "activate it first" in refused.json()["error"]["message"]
    assert count(session, ReferenceReanalysis) == 0
    started = as_admin.post("/api/v1/references/reanalyses", json={"reference_id": shipped.id})
    assert started.status_code == 202, started.text
    batch = started.json()
    assert (batch["state"], batch["n_trials"], batch["reference_model_id"]) == (
        "running",
        0,
        shipped.id,
    )
    assert as_admin.get(f"/api/v1/references/reanalyses/{batch['id']}").json() == batch
    assert [b["id"] for b in as_admin.get("/api/v1/references/reanalyses").json()] == [batch["id"]]
    again = as_admin.post("/api/v1/references/reanalyses", json={"reference_id": shipped.id})
    assert again.status_code == 409
