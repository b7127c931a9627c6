"""Feedback schedules: set by a cohort's instructors (or an admin), stored with each trial."""

from __future__ import annotations

from fastapi import APIRouter

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.progression import (
    CohortScheduleRead,
    CohortScheduleSet,
    SubjectScheduleRead,
    SubjectScheduleSet,
    TrialScheduleRead,
)
from forceskill.services.progression import schedules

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
