"""The evidence kept with each reference version: queued as a job when a version is stored
(the shipped one at first use, a site build when stored), computed once with its settings,
audited, and read back as ready, computing or failed (issue 23)."""

from __future__ import annotations

import dataclasses

import pytest
from sqlalchemy import select
from tests import factories

from forceskill.analysis.evidence import PRESPECIFIED
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.assessment import fitting, reference_evidence, reference_versions
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.services.errors import InvalidInput
from forceskill.services.jobs.registry import handler_for
from forceskill.storage.models import AuditEntry, ReferenceModel, UserRole
from forceskill.storage.models_jobs import Job, JobState


def _evidence_job(session, row: ReferenceModel) -> Job:  # type: ignore[no-untyped-def]
    return session.scalars(select(Job).where(Job.key == reference_evidence.evidence_key(row))).one()


def _run(session, session_factory, job: Job) -> list[tuple[float, str]]:  # type: ignore[no-untyped-def]
    seen: list[tuple[float, str]] = []
    handler_for(job.kind)(session_factory, dict(job.params), lambda f, m: seen.append((f, m)))
    session.expire_all()
    return seen


def test_the_shipped_reference_gets_its_evidence_as_a_job(session, session_factory):
    import_reference(session, None, reference_force_n=10.0)
    row = fitting.active_reference(session)
    job = _evidence_job(session, row)
    assert (job.kind, job.state, job.params["permutations"]) == (
        "reference.evidence",
        JobState.QUEUED,
        10_000,
    )
    state = reference_evidence.evidence_state(session, row)
    assert state["state"] == "computing" and "being computed" in state["message"]
    session.commit()
    seen = _run(session, session_factory, job)
    assert seen and all(0 <= f <= 1 for f, _ in seen)
    found = reference_evidence.evidence_state(session, row)
    assert found["state"] == "ready" and found["message"] is None
    stored = found["evidence"]
    assert stored["unit"] == "subject" and stored["permutations"] >= 1000
    assert stored["seed"] == 0 and stored["folds"] == 15  # 18 trials, A, C and D cut twice
    assert stored["prespecified"] == PRESPECIFIED.to_dict()
    assert set(stored["targets"]) == {"A", "B", "C", "D", "consensus"}
    for target, record in stored["targets"].items():
        assert record["permutation_p"] <= record["permutation_p_holm"] <= 1, target
        assert record["reliable"] == (
            record["permutation_p_holm"] < 0.05 and record["held_out_mae"] < record["baseline_mae"]
        )
        interval = record["interval"]
        assert interval["method"] == "CV+" and interval["level"] == 0.8
        assert interval["mean_width"] > 0 and 0 < interval["constant_mean_width"] <= 3
    assert set(stored["yardstick"]["raters"]) == {"A", "B", "C", "D"}
    entry = session.scalars(
        select(AuditEntry).where(AuditEntry.action == "evidence", AuditEntry.entity_id == row.id)
    ).one()
    assert entry.details["unit"] == "subject" and entry.details["permutations"] == 10_000
    _run(session, session_factory, job)  # a redone job keeps what is stored
    assert session.get_one(ReferenceModel, row.id).evidence == stored
    assert (
        session.scalar(
            select(AuditEntry.id).where(AuditEntry.action == "evidence").offset(1).limit(1)
        )
        is None
    )


def test_a_version_stored_without_its_evidence_says_so_until_asked(session):
    row = ReferenceModel(version="reference-old", settings={}, data={}, code_version="t", name="")
    session.add(row)
    session.flush()
    state = reference_evidence.evidence_state(session, row)
    assert state["state"] == "not_requested" and "an admin can compute it" in state["message"]
    assert reference_evidence.evidence_states(session, [row]) == {row.id: "not_requested"}
    job = reference_evidence.request_evidence(session, row, None)
    assert reference_evidence.request_evidence(session, row, None).id == job.id
    assert reference_evidence.evidence_states(session, [row]) == {row.id: "computing"}
    job.state, job.error = JobState.FAILED, "this reference keeps no subjects"
    session.flush()
    failed = reference_evidence.evidence_state(session, row)
    assert failed["state"] == "failed" and "keeps no subjects" in failed["message"]
    assert reference_evidence.evidence_states(session, [row]) == {row.id: "failed"}
    row.evidence = {"targets": {}}
    session.flush()
    assert reference_evidence.evidence_states(session, [row]) == {row.id: "ready"}


def test_a_reference_without_subjects_cannot_be_judged_leave_subject_out():
    model = fitting.shipped_reference()
    data = model.to_dict()
    del data["subjects"]
    with pytest.raises(InvalidInput) as refused:
        reference_evidence.compute(type(model).from_dict(data), lambda f, m: None)
    assert "keeps no subjects" in refused.value.message


def test_a_stored_site_version_queues_its_evidence_and_activating_one_without_it_too(
    session,
):  # type: ignore[no-untyped-def]
    site = dataclasses.replace(fitting.shipped_reference(), version="reference-site-evidence")
    row, created = reference_versions.store_version(
        session, site, name="Site", provenance={"source": "site"}, actor=None
    )
    assert created and _evidence_job(session, row).state is JobState.QUEUED
    old = ReferenceModel(version="reference-older", settings={}, data={}, code_version="t")
    session.add(old)
    session.flush()
    admin = factories.user(session, "evidence-admin@test.local", UserRole.ADMIN)
    principal = Principal(user=admin, scopes=frozenset(ROLE_SCOPES[UserRole.ADMIN]), via="session")
    reference_versions.activate_version(session, principal, old.id)
    assert _evidence_job(session, old).owner_id == admin.id
