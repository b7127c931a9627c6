"""The trial report's assessment over REST: one answer per expert, with its interval only where
the reference's evidence holds, else the plain-words sentence; a trainee-facing reading
compared with the surgeons, readable features."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from forceskill.services.assessment import fitting, reference_evidence
from forceskill.services.assessment.fitting import fit_unfitted
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.services.jobs.registry import handler_for
from forceskill.storage.models import CohortInstructor, Trial
from forceskill.storage.models_jobs import Job


@pytest.fixture
def reference(session, session_factory, world):  # type: ignore[no-untyped-def]
    """The shipped cohort fitted, its reference's evidence computed (as its job would)."""
    summary = import_reference(session, None, reference_force_n=10.0)
    session.add(CohortInstructor(cohort_id=summary.cohort_id, user_id=world.instructor.id))
    fit_unfitted(session)  # GETs read stored fits, they never fit
    session.commit()
    row = fitting.active_reference(session)
    job = session.scalars(select(Job).where(Job.key == reference_evidence.evidence_key(row))).one()
    handler_for(job.kind)(session_factory, dict(job.params), lambda f, m: None)
    session.expire_all()
    return {t.label: t for t in session.scalars(select(Trial))}


def test_trial_report_gives_a_score_only_where_the_evidence_holds(as_instructor, reference):
    body = as_instructor.get(f"/api/v1/figures/trials/{reference['C2'].id}").json()
    predictions = body["predictions"]["targets"]
    assert set(predictions) == {"A", "B", "C", "D", "consensus"}
    for expert in "ABCD":  # on the shipped reference no single expert's p survives Holm
        answer = predictions[expert]
        assert answer["reliable"] is False and answer["score"] is None, expert
        assert answer["statement"] == (
            f"force does not predict expert {expert}'s scores better than their average yet"
        )
    consensus = predictions["consensus"]
    assert consensus["reliable"] is True and consensus["statement"] is None
    assert 0 <= consensus["low"] <= consensus["score"] <= consensus["high"] <= 3
    figure = body["figures"]["predictions"]
    drawn = {c[0] for trace in figure["data"] for c in trace["customdata"]}
    assert drawn == {"consensus"}
    assert [n["x"] for n in figure["layout"]["annotations"]] == [0, 1, 2, 3]  # A-D: words


def test_the_reading_speaks_to_the_trainee_and_compares_with_the_surgeons(as_instructor, reference):
    body = as_instructor.get(f"/api/v1/figures/trials/{reference['C2'].id}").json()
    reading = " ".join(body["reading"])
    assert "You held your working force" in reading
    assert "the surgeons' every" in reading
    assert "optimum" not in reading
    assert "could not settle on one description" in reading  # C2: 2 of 8 starts agree
    for position in body["positions"]:
        assert position["meaning"] and position["n_surgeon_trials"] == 2
        assert position["surgeons_side"] in ("higher", "lower", None)
