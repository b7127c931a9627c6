"""GET /api/v1/xapi/outbox: the outbox's counts for admins only; an uploaded trial's fit job
writes its completed statement."""

from __future__ import annotations

from sqlalchemy import select
from tests.services.jobs_support import finish_job

from forceskill import reference_data
from forceskill.services.assessment import fitting
from forceskill.services.xapi import config as xapi_config
from forceskill.services.xapi import profile
from forceskill.services.xapi.config import XapiConfig
from forceskill.storage.models_xapi import XapiStatement


def test_admins_see_the_outbox_others_are_refused(as_admin, as_instructor, world):
    off = as_admin.get("/api/v1/xapi/outbox")
    assert off.status_code == 200, off.text
    assert off.json() == {
        "enabled": False,
        "counts": {"pending": 0, "sent": 0, "rejected": 0},
        "oldest_pending_at": None,
        "oldest_pending_error": None,
    }
    xapi_config.install(XapiConfig("http://127.0.0.1:9/xAPI/", "u", "p", "http://s/", 1.0, 1.0))
    try:
        rating = {"expert_id": world.expert.id, "trial_id": world.trial.id, "score": 1}
        rated = as_admin.post("/api/v1/ratings", json=rating)
        assert rated.status_code == 201, rated.text
        body = as_admin.get("/api/v1/xapi/outbox").json()
    finally:
        xapi_config.install(None)
    assert body["enabled"] is True and body["counts"]["pending"] == 1
    assert body["oldest_pending_at"] is not None
    refused = as_instructor.get("/api/v1/xapi/outbox")
    assert refused.status_code == 403
    assert refused.json()["error"]["code"]


def test_an_uploaded_trial_fitted_by_its_job_writes_one_completed_statement(
    as_trainee, app, session, world
):
    fitting.build_reference_model(session, None)
    session.commit()
    profiles = [[10.0 * f for f in p] for p in reference_data.load_trials()[1].profiles]
    xapi_config.install(XapiConfig("http://127.0.0.1:9/xAPI/", "u", "p", "http://s/", 1.0, 1.0))
    try:
        trial = as_trainee.post("/api/v1/trials", json={"subject_id": world.subject.id}).json()
        upload = as_trainee.put(
            f"/api/v1/trials/{trial['id']}/incisions",
            json={"unit": "newton", "sample_rate_hz": 30.0, "profiles": profiles},
        )
        assert upload.status_code == 200, upload.text
        job = finish_job(app, as_trainee.post(f"/api/v1/trials/{trial['id']}/fit"))
        assert job["state"] == "succeeded", job
    finally:
        xapi_config.install(None)
    session.expire_all()
    [row] = session.scalars(select(XapiStatement)).all()
    assert row.verb == "completed" and row.subject_id == world.subject.id
    assert row.statement["object"]["id"] == f"http://s/trial?id={trial['id']}"
    features = as_trainee.get(f"/api/v1/trials/{trial['id']}/features").json()["features"]
    assert row.statement["result"]["extensions"][profile.EXT_FEATURES] == features
