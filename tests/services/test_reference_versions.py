"""Site reference versions: built from chosen cohorts by a job, kept, activated, named by fits,
and an audited re-analysis batch that keeps the old fits (issue 12 item 7)."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select
from tests import factories

from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.assessment import fitting, reanalysis, reference_versions
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.services.assessment.stored import FitNeeded, fit_state, stored_fit
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.jobs.registry import handler_for
from forceskill.storage.models import (
    AuditEntry,
    Cohort,
    Expert,
    ModelFit,
    Rating,
    ReanalysisState,
    ReferenceModel,
    ReferenceReanalysis,
    Subject,
    SubjectRole,
    Trial,
    TrialFeatures,
    UserRole,
)
from forceskill.storage.models_jobs import Job, JobState


@pytest.fixture
def admin(session) -> Principal:  # type: ignore[no-untyped-def]
    user = factories.user(session, "refs-admin@test.local", UserRole.ADMIN)
    return Principal(user=user, scopes=frozenset(ROLE_SCOPES[UserRole.ADMIN]), via="session")


@pytest.fixture
def reference_cohort(session) -> int:  # type: ignore[no-untyped-def]
    """The shipped cohort imported, with the shipped reference stored and active (the default)."""
    cohort_id = import_reference(session, None, reference_force_n=10.0).cohort_id
    fitting.active_reference(session)
    return cohort_id


def count(session, model) -> int:  # type: ignore[no-untyped-def]
    return session.scalar(select(func.count()).select_from(model))


def run_job(session, session_factory, job: Job) -> tuple[dict, list[tuple[float, str]]]:  # type: ignore[no-untyped-def]
    """Run a queued job's handler as a worker would, recording its progress."""
    seen: list[tuple[float, str]] = []
    result = handler_for(job.kind)(
        session_factory, dict(job.params), lambda f, m: seen.append((f, m))
    )
    session.expire_all()
    return result, seen


def build_and_store(session, session_factory, admin, cohort_ids, name, **options):  # type: ignore[no-untyped-def]
    job = reference_versions.request_build(
        session, admin, name=name, cohort_ids=cohort_ids, **options
    )
    session.flush()
    result, _ = run_job(session, session_factory, job)
    return session.get_one(ReferenceModel, result["reference_id"]), result


def test_the_shipped_cohort_builds_the_shipped_reference(session, reference_cohort):
    plan = reference_versions.plan_build(session, [reference_cohort], include_unrated=True)
    assert len(plan.trials) == 18
    assert (plan.rated, plan.surgeons) == (15, 2)
    built = fitting.pipeline.build_reference(plan.trials).to_dict()
    shipped = fitting.shipped_reference().to_dict()
    assert built["version"] == shipped["version"]
    numbers = [k for k in shipped if k != "roles"]
    assert {k: built[k] for k in numbers} == {k: shipped[k] for k in numbers}
    # Roles agree but for the unlabelled trial T, stored with the subject role "other".
    differ = [(a, b) for a, b in zip(built["roles"], shipped["roles"], strict=True) if a != b]
    assert differ == [("other", "unlabelled")]


def test_an_identical_build_returns_the_stored_version(
    session, session_factory, admin, reference_cohort
):
    versions = count(session, ReferenceModel)
    row, result = build_and_store(
        session, session_factory, admin, [reference_cohort], "Same again", include_unrated=True
    )
    assert result["created"] is False
    assert row.name == fitting.SHIPPED_NAME and row.is_active
    assert count(session, ReferenceModel) == versions


def test_a_build_learns_from_rated_and_surgeon_trials_only(session, reference_cohort):
    plan = reference_versions.plan_build(session, [reference_cohort], include_unrated=False)
    assert len(plan.trials) == 17
    assert plan.left_out == {"T": "neither rated nor a surgeon's"}
    assert plan.provenance()["n_left_out"] == 1
    t = session.scalar(select(Trial).where(Trial.label == "T"))
    other_scale = Expert(code="Z", name="Expert Z")
    session.add(other_scale)
    session.flush()
    session.add(
        Rating(expert_id=other_scale.id, trial_id=t.id, score=4.0, scale_min=0.0, scale_max=5.0)
    )
    session.flush()
    session.expire_all()
    plan = reference_versions.plan_build(session, [reference_cohort], include_unrated=False)
    assert plan.left_out == {"T": "expert Z's 4 on 0-5 is not a score on 0-3"}


def test_a_build_learns_a_score_between_whole_points_as_stored(session, reference_cohort):
    """A rating entered on a 0-5 scale is stored in proportion on 0-3 (4 / 5 as 2.4): a build
    learns 2.4, not a rounded or truncated 2, and no trial is left out for it."""
    t = session.scalar(select(Trial).where(Trial.label == "T"))
    rater = Expert(code="Z", name="Expert Z", scale_max=5)
    session.add(rater)
    session.flush()
    session.add(Rating(expert_id=rater.id, trial_id=t.id, score=2.4, raw_score=4.0,
                       raw_scale_max=5.0))  # fmt: skip
    session.flush()
    session.expire_all()
    plan = reference_versions.plan_build(session, [reference_cohort], include_unrated=False)
    assert plan.left_out == {}
    (learned,) = [trial.scores for trial in plan.trials if trial.label == "T"]
    assert learned == {"Z": 2.4}


def test_trials_of_two_subjects_sharing_a_label_keep_apart_in_a_build(session, reference_cohort):
    """Labels are unique per subject only, and a reference keys its trials by name: the shared
    label was given twice (the pipeline refuses a build with repeated labels)."""
    site = Cohort(name="Site cohort")
    session.add(site)
    session.flush()
    subject = Subject(code="S01", cohort_id=site.id, role=SubjectRole.STUDENT)
    session.add(subject)
    session.flush()
    factories.trial(session, subject, 1).label = "F"
    factories.trial(session, subject, 2).label = "T"
    session.flush()
    plan = reference_versions.plan_build(session, [reference_cohort, site.id], True)
    labels = [t.label for t in plan.trials]
    assert len(labels) == len(set(labels)) == 20
    assert {"F/F", "S01/F", "T/T", "S01/T", "A1"} <= set(labels) and "F" not in labels
    scores = {t.label: dict(t.scores) for t in plan.trials}
    assert scores["S01/F"] == {} and scores["F/F"] == {"A": 0, "B": 0, "C": 0, "D": 0}
    plan = reference_versions.plan_build(session, [reference_cohort, site.id], False)
    assert plan.left_out == {
        "S01/F": "neither rated nor a surgeon's",
        "S01/T": "neither rated nor a surgeon's",
        "T/T": "neither rated nor a surgeon's",
    }


def test_a_build_of_too_many_trials_is_refused(session, reference_cohort, monkeypatch):
    monkeypatch.setattr(reference_versions, "MAX_BUILD_TRIALS", 16)
    with pytest.raises(InvalidInput) as refused:
        reference_versions.plan_build(session, [reference_cohort], include_unrated=False)
    assert refused.value.message.startswith("the chosen cohorts give 17 trials to learn from")


def test_too_few_rated_or_surgeon_trials_are_refused_with_nothing_changed(
    session, admin, reference_cohort
):
    small = Cohort(name="Two trainees")
    session.add(small)
    session.flush()
    for code in ("N1", "N2"):
        subject = Subject(code=code, cohort_id=small.id, role=SubjectRole.STUDENT)
        session.add(subject)
        session.flush()
        factories.trial(session, subject, 1)
    before = (count(session, Job), count(session, ReferenceModel), count(session, AuditEntry))
    with pytest.raises(InvalidInput) as refused:
        reference_versions.request_build(session, admin, name="Too small", cohort_ids=[small.id])
    assert "at least 8 rated trials and 2 surgeons' trials" in refused.value.message
    assert "give 0 rated and 0 surgeons' trials" in refused.value.message
    with pytest.raises(InvalidInput):
        reference_versions.request_build(session, admin, name="None", cohort_ids=[])
    after = (count(session, Job), count(session, ReferenceModel), count(session, AuditEntry))
    assert after == before


def test_a_built_version_is_kept_activated_with_audit_and_named_by_new_fits(
    session, session_factory, admin, reference_cohort
):
    shipped = fitting.active_reference(session)
    job = reference_versions.request_build(
        session, admin, name="Site reference 1", cohort_ids=[reference_cohort]
    )
    again = reference_versions.request_build(
        session, admin, name="Site reference 1", cohort_ids=[reference_cohort]
    )
    assert again.id == job.id  # the same inputs are the same job
    session.flush()
    result, progress = run_job(session, session_factory, job)
    assert result["created"] is True
    assert result["result_url"] == f"/api/v1/references/{result['reference_id']}"
    fractions = [f for f, _ in progress]
    assert fractions == sorted(fractions) and fractions[-1] >= 0.9
    assert any("leave-one-out fold" in m for _, m in progress)
    site = session.get_one(ReferenceModel, result["reference_id"])
    assert (site.name, site.is_active) == ("Site reference 1", False)
    assert site.built_by_id == admin.user.id
    assert site.provenance["n_trials"] == 17 and site.version != shipped.version
    assert fitting.active_reference(session).id == shipped.id  # built, not yet active

    reference_versions.activate_version(session, admin, site.id)
    session.expire_all()
    assert fitting.active_reference(session).id == site.id
    assert session.get_one(ReferenceModel, shipped.id).is_active is False  # kept, inactive
    entry = session.scalars(
        select(AuditEntry).where(AuditEntry.action == "activate", AuditEntry.entity_id == site.id)
    ).one()
    assert entry.details == {"version": site.version, "previous": shipped.version}
    assert entry.user_id == admin.user.id

    trial = session.scalar(select(Trial).where(Trial.label == "F"))
    outcome = fitting.fit_trial(session, trial, admin.user)
    assert outcome.features.reference_model_id == site.id
    assert outcome.analysis["reference_name"] == "Site reference 1"
    assert outcome.analysis["reference_version"] == site.version


def test_reanalysis_is_an_audited_batch_that_keeps_old_fits(
    session, session_factory, admin, reference_cohort
):
    shipped = fitting.active_reference(session)
    labels = ["B", "E", "SA"]
    trials = [session.scalar(select(Trial).where(Trial.label == label)) for label in labels]
    for trial in trials:
        fitting.fit_trial(session, trial)
    broken = trials[0]
    broken.incisions.clear()  # its fit on the shipped version stays; it cannot be fitted again
    session.flush()
    site, _ = build_and_store(session, session_factory, admin, [reference_cohort], "Site v2")
    with pytest.raises(Conflict):  # not active yet: refused, nothing changed
        reanalysis.request_reanalysis(session, admin, site.id)
    assert count(session, ReferenceReanalysis) == 0
    reference_versions.activate_version(session, admin, site.id)

    batch = reanalysis.request_reanalysis(session, admin, site.id)
    assert (batch.n_trials, batch.state) == (3, ReanalysisState.RUNNING)
    with pytest.raises(Conflict):  # one running batch per version
        reanalysis.request_reanalysis(session, admin, site.id)
    session.flush()
    job = session.get_one(Job, batch.job_id)
    result, progress = run_job(session, session_factory, job)
    assert (result["n_trials"], result["n_reanalysed"], result["n_failed"]) == (3, 2, 1)
    assert progress[-1][0] == 1.0
    batch = session.get_one(ReferenceReanalysis, batch.id)
    assert (batch.state, batch.n_reanalysed, batch.n_failed) == (ReanalysisState.COMPLETE, 2, 1)
    assert list(batch.failures) == ["B"] and "no incisions" in batch.failures["B"]
    assert batch.finished_at is not None

    def fits_on(reference_id: int) -> set[str]:
        return set(
            session.scalars(
                select(Trial.label)
                .join(ModelFit, ModelFit.trial_id == Trial.id)
                .join(TrialFeatures, TrialFeatures.model_fit_id == ModelFit.id)
                .where(TrialFeatures.reference_model_id == reference_id)
            )
        )

    assert fits_on(shipped.id) == set(labels)  # the old fits are kept
    assert fits_on(site.id) == {"E", "SA"}
    actions = {
        e.action: e.details
        for e in session.scalars(select(AuditEntry).where(AuditEntry.entity == "reference_model"))
    }
    assert actions["reanalyse"]["trials"] == 3
    assert (actions["reanalysed"]["reanalysed"], actions["reanalysed"]["failed"]) == (2, 1)
    assert reanalysis.pending_trial_ids(session, site.id) == [broken.id]

    # A batch whose job ended without finishing it (a killed worker) no longer blocks the next.
    stuck = reanalysis.request_reanalysis(session, admin, site.id)
    session.get_one(Job, stuck.job_id).state = JobState.FAILED
    session.flush()
    after = reanalysis.request_reanalysis(session, admin, site.id)
    assert (stuck.state, after.state) == (ReanalysisState.FAILED, ReanalysisState.RUNNING)


def test_a_trial_analysed_on_an_earlier_version_names_it_and_is_not_refitted_by_reading(
    session, session_factory, admin, reference_cohort
):
    shipped = fitting.active_reference(session)
    analysed, never = (session.scalar(select(Trial).where(Trial.label == x)) for x in ("E", "G"))
    fitting.fit_trial(session, analysed)
    site, _ = build_and_store(session, session_factory, admin, [reference_cohort], "Site v3")
    reference_versions.activate_version(session, admin, site.id)
    session.expire_all()
    fits_before = count(session, ModelFit)

    with pytest.raises(FitNeeded) as moved:
        stored_fit(session, analysed)
    assert moved.value.details["analysed_on"] == {"version": shipped.version, "name": shipped.name}
    assert "re-analyses trials against the active reference" in moved.value.message
    with pytest.raises(FitNeeded) as fresh:
        stored_fit(session, never)
    assert "analysed_on" not in fresh.value.details
    assert count(session, ModelFit) == fits_before  # reading fitted nothing


def test_the_fit_state_says_fitted_on_an_earlier_version_or_not_fitted(
    session, session_factory, admin, reference_cohort
):
    analysed, never = (session.scalar(select(Trial).where(Trial.label == x)) for x in ("E", "G"))
    fitting.fit_trial(session, analysed)
    shipped = fitting.active_reference(session)
    assert fit_state(session, analysed)["state"] == "fitted"
    assert fit_state(session, never)["state"] == "not_fitted"
    site, _ = build_and_store(session, session_factory, admin, [reference_cohort], "Site v4")
    reference_versions.activate_version(session, admin, site.id)
    session.expire_all()
    moved = fit_state(session, analysed)
    assert moved["state"] == "analysed_on_other"
    assert moved["analysed_on"] == {"version": shipped.version, "name": shipped.name}
    assert (moved["reference_version"], moved["reference_name"]) == (site.version, "Site v4")
    assert fit_state(session, never)["state"] == "not_fitted"
