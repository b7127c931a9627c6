"""Progression: feedback schedules and criteria set by a cohort's instructors (or an admin),
stored with each trial; each trainee's and the cohort's progression under them."""

from __future__ import annotations

from fastapi import APIRouter

from forceskill.api.deps import CurrentPrincipal, DbSession, SiteSettings, require_scope
from forceskill.api.schemas.progression import (
    AssessRead,
    CohortCriterionRead,
    CohortProgressRead,
    CohortScheduleRead,
    CohortScheduleSet,
    CriterionRead,
    CriterionSet,
    GoalSet,
    SelfAssessmentSet,
    SubjectProgressRead,
    SubjectScheduleRead,
    SubjectScheduleSet,
    TrialGoalRead,
    TrialScheduleRead,
)
from forceskill.services.assessment.proficiency_standard import StandardMethod
from forceskill.services.progression import criteria, goals, outcomes, progress, schedules
from forceskill.views import progression as views

router = APIRouter(prefix="/progression", tags=["progression"])


@router.get(
    "/cohorts/{cohort_id}/schedule",
    response_model=CohortScheduleRead,
    dependencies=[require_scope("read")],
)
def read_cohort_schedule(
    cohort_id: int, principal: CurrentPrincipal, session: DbSession
) -> CohortScheduleRead:
    """The cohort's default feedback schedule (continuous and 7 days when never set)."""
    return CohortScheduleRead(**schedules.cohort_schedule(session, principal, cohort_id))


@router.put(
    "/cohorts/{cohort_id}/schedule",
    response_model=CohortScheduleRead,
    dependencies=[require_scope("write")],
)
def set_cohort_schedule(
    cohort_id: int, body: CohortScheduleSet, principal: CurrentPrincipal, session: DbSession
) -> CohortScheduleRead:
    """Set the cohort's default schedule; trials already created keep theirs."""
    result = schedules.set_cohort_schedule(
        session, principal, cohort_id, kind=body.kind, retention_days=body.retention_days
    )
    return CohortScheduleRead(**result)


@router.get(
    "/subjects/{subject_id}/schedule",
    response_model=SubjectScheduleRead,
    dependencies=[require_scope("read")],
)
def read_subject_schedule(
    subject_id: int, principal: CurrentPrincipal, session: DbSession
) -> SubjectScheduleRead:
    """The subject's override, and the schedule their next trial records under."""
    return SubjectScheduleRead(**schedules.subject_schedule(session, principal, subject_id))


@router.put(
    "/subjects/{subject_id}/schedule",
    response_model=SubjectScheduleRead,
    dependencies=[require_scope("write")],
)
def set_subject_schedule(
    subject_id: int, body: SubjectScheduleSet, principal: CurrentPrincipal, session: DbSession
) -> SubjectScheduleRead:
    """Override the cohort's schedule for one subject (``kind: null`` removes the override)."""
    result = schedules.set_subject_schedule(session, principal, subject_id, kind=body.kind)
    return SubjectScheduleRead(**result)


@router.get(
    "/trials/{trial_id}/schedule",
    response_model=TrialScheduleRead,
    dependencies=[require_scope("read")],
)
def read_trial_schedule(
    trial_id: int, principal: CurrentPrincipal, session: DbSession
) -> TrialScheduleRead:
    """The schedule the trial was recorded under (stored when it was created)."""
    return TrialScheduleRead(**schedules.trial_schedule(session, principal, trial_id))


@router.get(
    "/cohorts/{cohort_id}/criterion",
    response_model=CohortCriterionRead,
    dependencies=[require_scope("read")],
)
def read_cohort_criterion(
    cohort_id: int, principal: CurrentPrincipal, session: DbSession, settings: SiteSettings
) -> CohortCriterionRead:
    """The cohort's criterion in force, its earlier versions, and whether features can be used."""
    site = StandardMethod.of(settings)
    return CohortCriterionRead(**criteria.cohort_criterion(session, principal, cohort_id, site))


@router.put(
    "/cohorts/{cohort_id}/criterion",
    response_model=CriterionRead,
    dependencies=[require_scope("write")],
)
def set_cohort_criterion(
    cohort_id: int,
    body: CriterionSet,
    principal: CurrentPrincipal,
    session: DbSession,
    settings: SiteSettings,
) -> CriterionRead:
    """Add a version of the cohort's criterion; outcomes already stored keep theirs."""
    site = StandardMethod.of(settings)
    return CriterionRead(
        **criteria.set_criterion(session, principal, cohort_id, body.to_input(), site)
    )


@router.post(
    "/cohorts/{cohort_id}/outcomes",
    response_model=AssessRead,
    dependencies=[require_scope("write")],
)
def assess_unjudged(cohort_id: int, principal: CurrentPrincipal, session: DbSession) -> AssessRead:
    """Judge the cohort's fitted trials without an outcome by the criterion in force."""
    return AssessRead(**outcomes.assess_unjudged(session, principal, cohort_id))


@router.get(
    "/subjects/{subject_id}",
    response_model=SubjectProgressRead,
    dependencies=[require_scope("read")],
)
def read_subject_progress(
    subject_id: int, principal: CurrentPrincipal, session: DbSession
) -> SubjectProgressRead:
    """The subject's outcomes, sequential tests, learning curve, retention and figures."""
    result = progress.subject_progress(session, principal, subject_id)
    return SubjectProgressRead(**result, figures=views.subject_progress_figures(result))


@router.get(
    "/cohorts/{cohort_id}",
    response_model=CohortProgressRead,
    dependencies=[require_scope("read")],
)
def read_cohort_progress(
    cohort_id: int, principal: CurrentPrincipal, session: DbSession
) -> CohortProgressRead:
    """The cohort's progression table and alerts (instructors and admins)."""
    result = progress.cohort_progress(session, principal, cohort_id)
    figures = (
        {"trials_to_proficiency": views.trials_to_proficiency_figure(result["subjects"])}
        if result["subjects"]
        else {}
    )
    return CohortProgressRead(**result, figures=figures)


@router.get(
    "/trials/{trial_id}/goal",
    response_model=TrialGoalRead,
    dependencies=[require_scope("read")],
)
def read_trial_goal(
    trial_id: int, principal: CurrentPrincipal, session: DbSession
) -> TrialGoalRead:
    """The trainee's goal for the trial (with whether it was met) and their self-assessment."""
    return TrialGoalRead(**goals.trial_goal(session, principal, trial_id))


@router.put(
    "/trials/{trial_id}/goal",
    response_model=TrialGoalRead,
    dependencies=[require_scope("write")],
)
def set_trial_goal(
    trial_id: int, body: GoalSet, principal: CurrentPrincipal, session: DbSession
) -> TrialGoalRead:
    """Set the goal of a trial that records (its trainee only; 409 once it has stopped)."""
    result = goals.set_goal(
        session,
        principal,
        trial_id,
        text=body.text,
        metric=body.metric,
        comparison=body.comparison,
        value=body.value,
    )
    return TrialGoalRead(**result)


@router.put(
    "/trials/{trial_id}/self-assessment",
    response_model=TrialGoalRead,
    dependencies=[require_scope("write")],
)
def set_self_assessment(
    trial_id: int, body: SelfAssessmentSet, principal: CurrentPrincipal, session: DbSession
) -> TrialGoalRead:
    """The trainee rates their own completed trial, 0-3 (409 while it still records)."""
    result = goals.rate_self(session, principal, trial_id, score=body.score, comment=body.comment)
    return TrialGoalRead(**result)
