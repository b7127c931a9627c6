"""The evidence kept with a reference version over REST (issue 23): the version's JSON carries
it (or says it is being computed), a trial's predictions give a score only where the evidence
holds, the trial report headlines nothing else, and admins alone ask for it again."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import select

from forceskill.analysis.evidence import PRESPECIFIED, score_targets
from forceskill.services.assessment import fitting, reference_evidence
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.services.jobs.registry import handler_for
from forceskill.storage.models import CohortInstructor, Trial
from forceskill.storage.models_jobs import Job

PLAIN = "force does not predict expert A's scores better than their average yet"


@pytest.fixture
def fitted(session, world):  # type: ignore[no-untyped-def]
    """The shipped cohort with two of its trials (F, SB) fitted on the shipped reference, whose
    evidence job is queued but not run."""
    summary = import_reference(session, None, reference_force_n=10.0)
    session.add(CohortInstructor(cohort_id=summary.cohort_id, user_id=world.instructor.id))
    trials = {
        t.label: t for t in session.scalars(select(Trial).where(Trial.label.in_(["F", "SB"])))
    }
    for trial in trials.values():
        fitting.fit_trial(session, trial)
    session.commit()
    return trials


def _run_evidence(session, session_factory) -> None:  # type: ignore[no-untyped-def]
    row = fitting.active_reference(session)
    job = session.scalars(select(Job).where(Job.key == reference_evidence.evidence_key(row))).one()
    handler_for(job.kind)(session_factory, dict(job.params), lambda f, m: None)
    session.expire_all()


def test_predictions_wait_for_the_evidence_then_show_only_what_it_holds(
    session, session_factory, as_admin, as_instructor, fitted
):  # type: ignore[no-untyped-def]
    row = fitting.active_reference(session)
    detail = as_admin.get(f"/api/v1/references/{row.id}").json()
    assert detail["evidence"]["state"] == "computing" and detail["evidence"]["evidence"] is None
    assert detail["evidence_state"] == "computing"
    url = f"/api/v1/trials/{fitted['F'].id}/predictions"
    waiting = as_instructor.get(url).json()["evidence"]
    assert (waiting["state"], waiting["targets"]) == ("computing", {})
    report = as_instructor.get(f"/api/v1/figures/trials/{fitted['F'].id}").json()
    assert report["prediction_headline"]["sentence"] == "No predicted score is shown yet."
    assert "predictions" not in report["figures"]

    _run_evidence(session, session_factory)
    stored = as_admin.get(f"/api/v1/references/{row.id}").json()["evidence"]
    assert stored["state"] == "ready"
    listed = as_admin.get("/api/v1/references").json()
    assert [(v["id"], v["evidence_state"]) for v in listed] == [(row.id, "ready")]
    evidence = stored["evidence"]
    assert evidence["prespecified"] == PRESPECIFIED.to_dict()
    assert (evidence["unit"], evidence["permutations"], evidence["seed"]) == ("subject", 10_000, 0)
    assert set(evidence["yardstick"]["raters"]) == {"A", "B", "C", "D"}
    answers = as_instructor.get(url).json()["evidence"]
    assert answers["state"] == "ready" and answers["unit"] == "subject"
    for target, answer in answers["targets"].items():
        verdict = evidence["targets"][target]
        assert answer["permutation_p_holm"] == verdict["permutation_p_holm"], target
        assert answer["reliable"] == verdict["reliable"] == (verdict["permutation_p_holm"] < 0.05)
        assert answer["mean_width"] == verdict["interval"]["mean_width"]
        assert answer["constant_low"] <= answer["constant"] <= answer["constant_high"]
        if answer["reliable"]:
            assert (
                answer["low"] <= answer["score"] <= answer["high"] and answer["statement"] is None
            )
        else:
            assert answer["score"] is None and answer["low"] is None and answer["high"] is None
    # F is a reference trial: answered as the evidence judged it, without its subject
    held_out = evidence["trials"]["F"]["predictions"]["consensus"]
    consensus = answers["targets"]["consensus"]
    assert consensus["held_out"] is True and consensus["reliable"] is True
    assert (consensus["score"], consensus["low"], consensus["high"]) == (
        held_out["score"],
        held_out["low"],
        held_out["high"],
    )
    a = answers["targets"]["A"]
    assert a["reliable"] is False and a["statement"] == PLAIN
    report = as_instructor.get(f"/api/v1/figures/trials/{fitted['F'].id}").json()
    assert report["prediction_headline"]["shown"] is True
    assert report["prediction_headline"]["score"] == consensus["score"]
    assert (
        "Force does not predict expert A's scores better than their average yet"
        in (report["expert_answers_note"])
    )
    assert report["predictions"]["targets"]["A"]["score"] is None


def test_the_first_round_rule_no_longer_decides_and_the_active_reference_carries_it(
    session, session_factory, as_trainee, as_admin, as_instructor, fitted
):  # type: ignore[no-untyped-def]
    """Expert B beats guessing the average in the first round (nested LOO) yet its corrected p
    is not below 0.05: the pages give no B score."""
    _run_evidence(session, session_factory)
    first_round = as_instructor.get(f"/api/v1/trials/{fitted['F'].id}/predictions").json()
    assert first_round["predictions"]["B"]["beats_baseline"] is True
    b = first_round["evidence"]["targets"]["B"]
    assert b["reliable"] is False and b["score"] is None and b["permutation_p_holm"] >= 0.05
    reference = as_trainee.get("/api/v1/reference").json()
    assert reference["evidence"]["state"] == "ready"
    assert "trials" not in reference["evidence"]["evidence"]  # other subjects' answers: admins'
    assert reference["evidence"]["evidence"]["targets"]["B"]["reliable"] is False
    cohort = as_instructor.get("/api/v1/figures/cohort").json()["evidence"]
    assert cohort["state"] == "ready" and cohort["unit"] == "subject"
    assert (
        cohort["targets"]["B"]["reliable"] is False and cohort["targets"]["consensus"]["reliable"]
    )
    assert set(cohort["yardstick"]["raters"]) == {"A", "B", "C", "D"}
    subject = as_instructor.get(f"/api/v1/figures/subjects/{fitted['F'].subject_id}").json()
    assert set(subject["score_predictors"]) == {"consensus"}  # the curves the evidence allows
    holm = cohort["targets"]["A"]["permutation_p_holm"]
    assert subject["score_evidence"]["statements"]["A"] == (
        f"Force does not predict expert A's scores better than their average yet (p = {holm:.3f} "
        "after Holm's correction)."
    )


def test_only_an_admin_asks_for_a_versions_evidence(session, as_admin, as_instructor, fitted):  # type: ignore[no-untyped-def]
    row = fitting.active_reference(session)
    queued = session.scalars(
        select(Job).where(Job.key == reference_evidence.evidence_key(row))
    ).one()
    asked = as_admin.post(f"/api/v1/references/{row.id}/evidence")
    assert asked.status_code == 202 and asked.json()["id"] == queued.id
    assert asked.headers["location"] == f"/api/v1/jobs/{queued.id}"
    assert as_instructor.post(f"/api/v1/references/{row.id}/evidence").status_code == 403
    assert as_admin.post("/api/v1/references/999999/evidence").status_code == 404
    assert as_admin.post("/api/v1/references/0/evidence").status_code == 422


def test_a_new_trial_gets_the_prespecified_score_with_its_cv_plus_interval(
    session, session_factory, world, as_trainee, fitted
):  # type: ignore[no-untyped-def]
    """A trainee's trial that is no reference trial: 1-NN on the whole reference, its CV+
    interval from the models learnt without each subject; still no number for expert A."""
    source = session.scalars(select(Trial).where(Trial.label == "B")).one()
    profiles = [[0.97 * f for f in incision.force_normalised] for incision in source.incisions]
    trial = as_trainee.post("/api/v1/trials", json={"subject_id": world.subject.id}).json()
    url = f"/api/v1/trials/{trial['id']}"
    assert as_trainee.put(f"{url}/incisions", json={"profiles": profiles}).status_code == 200
    fitting.fit_trial(session, session.get_one(Trial, trial["id"]))
    session.commit()
    _run_evidence(session, session_factory)
    answers = as_trainee.get(f"{url}/predictions").json()["evidence"]
    consensus, expert_a = answers["targets"]["consensus"], answers["targets"]["A"]
    assert consensus["held_out"] is False and consensus["reliable"] is True
    assert 0 <= consensus["low"] <= consensus["score"] <= consensus["high"] <= 3
    model = fitting.reference_of(fitting.active_reference(session))
    rated = score_targets(model.scores)["consensus"]
    assert consensus["score"] in set(rated[np.isfinite(rated)].tolist())  # one trial's (1-NN)
    assert expert_a["score"] is None and expert_a["statement"] == PLAIN
