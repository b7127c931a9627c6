"""The trial report's assessment over REST: one answer per expert with its interval or the
honest sentence, a trainee-facing reading compared with the surgeons, readable features."""

from __future__ import annotations

import pytest
from sqlalchemy import select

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


def test_trial_report_gives_one_answer_per_expert_or_the_sentence(as_instructor, reference):
    body = as_instructor.get(f"/api/v1/figures/trials/{reference['C2'].id}").json()
    predictions = body["predictions"]
    assert set(predictions) == {"A", "B", "C", "D", "consensus"}
    c = predictions["C"]
    assert c["beats_baseline"] is False and c["reliable"] is False
    assert c["statement"].startswith("force does not predict this expert's score")
    assert "for always guessing the average" in c["statement"]
    a = predictions["A"]
    assert a["beats_baseline"] is True and a["statement"] is None
    assert 0 <= a["low"] <= a["score"] <= a["high"] <= 3
    figure = body["figures"]["predictions"]
    (trace,) = figure["data"]
    assert "expert C" not in trace["x"] and "expert A" in trace["x"]
    assert [n["x"] for n in figure["layout"]["annotations"]] == ["expert C"]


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
