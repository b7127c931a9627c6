"""Finding 15 (issue 10): a trial that cannot be analysed (a trainee's 2 x 3-sample upload) is
skipped and listed with its reason by the cohort analytics, never a 422 for every viewer."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from forceskill.services.assessment.fitting import fit_unfitted
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.storage.models import CohortInstructor, Trial


@pytest.fixture
def short_trial(session, world, as_trainee):  # type: ignore[no-untyped-def]
    """The reference cohort (visible to the instructor) and a trainee's unfittable trial."""
    summary = import_reference(session, None, reference_force_n=10.0)
    session.add(CohortInstructor(cohort_id=summary.cohort_id, user_id=world.instructor.id))
    fit_unfitted(session)  # GETs read stored fits, they never fit
    session.commit()
    trial = as_trainee.post("/api/v1/trials", json={"subject_id": world.subject.id}).json()
    upload = as_trainee.put(
        f"/api/v1/trials/{trial['id']}/incisions", json={"profiles": [[0.1, 0.2, 0.3]] * 2}
    )
    assert upload.status_code == 200, upload.text
    return trial


def test_finding_15_unanalysable_trial_is_skipped_and_listed(as_instructor, short_trial, world):
    for query in (f"?cohort_id={world.cohort.id}", ""):
        response = as_instructor.get(f"/api/v1/analytics/cohort{query}")
        assert response.status_code == 200, response.text
        body = response.json()
        skipped = {s["label"]: s for s in body["skipped"]}
        assert short_trial["label"] in skipped
        assert skipped[short_trial["label"]]["trial_id"] == short_trial["id"]
        assert skipped[short_trial["label"]]["reason"]
        assert short_trial["id"] not in {p["trial_id"] for p in body["points"]}
    assert len(body["points"]) >= 18  # the whole reference cohort is still analysed


def test_finding_15_the_trainee_also_gets_their_analytics(as_trainee, short_trial, session):
    response = as_trainee.get("/api/v1/analytics/cohort")
    assert response.status_code == 200, response.text
    assert short_trial["label"] in {s["label"] for s in response.json()["skipped"]}
    assert session.scalar(select(Trial).where(Trial.id == short_trial["id"])) is not None
