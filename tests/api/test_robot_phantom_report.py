"""The Robot lab's phantom report and thesis-settings studies over REST (issue 14)."""

from __future__ import annotations

import dataclasses

from sqlalchemy import func, select
from tests.services.jobs_support import finish_job

from forceskill.services.assessment.fitting import shipped_reference
from forceskill.services.robot import phantom_report
from forceskill.storage.models_jobs import Job

REPORT = "/api/v1/robot/phantom-report"
STUDIES = "/api/v1/robot/studies"


def test_trainees_cannot_ask_for_the_phantom_report(as_trainee):
    response = as_trainee.post(REPORT, json={})
    assert response.status_code == 403, response.text
    assert response.json()["error"]["code"] == "forbidden"


def test_phantom_report_is_a_job_beside_the_thesis_values(app, as_instructor, session):
    """The report is computed by a job (not in a request); asking again is the same job."""
    jobs_before = session.scalar(select(func.count()).select_from(Job))
    bad = as_instructor.post(REPORT, json={"settings": "paper"})
    assert bad.status_code == 422 and "error" in bad.json()
    assert session.scalar(select(func.count()).select_from(Job)) == jobs_before

    response = as_instructor.post(REPORT, json={"settings": "thesis"})
    job = finish_job(app, response)
    assert job["state"] == "succeeded", job
    assert as_instructor.post(REPORT, json={"settings": "thesis"}).json()["id"] == job["id"]
    report = as_instructor.get(job["result_url"]).json()
    assert report["simulated"] is True and "SIMULATED" in report["label"]
    assert report["thesis"]["correlations"]["smoothness"] == 0.74
    assert list(report["modes"]) == ["thesis"]
    thesis = report["modes"]["thesis"]
    assert thesis["trials"] == 21 and thesis["rhos"][0] == 1.0 and thesis["rhos"][-1] == 7.0
    assert thesis["features"]["smoothness"]["r"] > 0
    assert set(thesis["experts"]) == {"A", "B", "C", "D"}
    assert len(thesis["features"]["smoothness"]["r_interval"]) == 2


def test_a_report_of_an_older_format_is_not_served_again(app, as_instructor, monkeypatch):
    """A stored report names the report format it was computed in: new code, new job."""
    first = finish_job(app, as_instructor.post(REPORT, json={"settings": "thesis"}))
    assert first["state"] == "succeeded", first
    monkeypatch.setattr(phantom_report, "REPORT_FORMAT", phantom_report.REPORT_FORMAT + 1)
    again = as_instructor.post(REPORT, json={"settings": "thesis"})
    assert again.status_code == 202, again.text
    assert again.json()["id"] != first["id"]


def test_thesis_settings_study_starts_at_rho_one_with_a_raw_epsilon(as_instructor):
    body = {"name": "thesis", "mode": "robot", "objective": "feature", "target": "smoothness"}
    created = as_instructor.post(STUDIES, json=body | {"settings_mode": "thesis"})
    assert created.status_code == 201, created.text
    study = created.json()
    assert study["settings"]["settings_mode"] == "thesis"
    assert study["settings"]["bayesopt"]["epsilon"] == 2.0
    assert study["settings"]["bayesopt"]["epsilon_units"] == "raw"
    asked = as_instructor.post(f"{STUDIES}/{study['id']}/ask")
    assert asked.status_code == 200, asked.text
    assert asked.json()["rho"] == 1.0
    default = as_instructor.post(STUDIES, json=body).json()
    assert default["settings"]["settings_mode"] == "forceskill"
    assert default["settings"]["bayesopt"]["epsilon_units"] == "standardised"


def test_a_report_asked_on_one_reference_is_not_computed_on_another(
    app, as_instructor, monkeypatch
):
    """The job names the reference it was asked on; if another is active when it runs, it
    fails saying so instead of storing a report of the wrong reference under its key."""
    response = as_instructor.post(REPORT, json={"settings": "thesis"})
    assert response.status_code == 202, response.text
    other = dataclasses.replace(shipped_reference(), version="another-reference")
    monkeypatch.setattr(phantom_report, "report_reference", lambda *_: other)
    job = finish_job(app, response)
    assert job["state"] == "failed" and "active reference changed" in job["error"], job
