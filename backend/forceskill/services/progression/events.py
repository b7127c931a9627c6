"""Reaching proficiency and relapsing, stored as events when they happen (issue 24 item 1).

``record`` runs the subject's sequential tests (:func:`progress.sequence_tests`, the same the
reports draw) over their stored outcomes under a criterion version and stores what they find
that is not stored yet, in the caller's transaction, with its xAPI statement. It is called where
an outcome is stored (``outcomes``) and where a version is set (``criteria``), so an event
exists exactly when the stored outcomes and the version in force say it happened.

Once per subject, kind and version (a unique key; a concurrent recorder's insert that lost is
skipped in a savepoint): judging again, re-reading or recomputing never duplicates one. A stored
event is history and is never edited or removed by a later version: a new version that the
trainee's stored outcomes already meet records its own event (``cause`` ``criterion``), beside
the earlier one, and its xAPI statement names that version.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from forceskill.services.progression import progress
from forceskill.services.xapi import events as xapi_events
from forceskill.storage.models import Subject
from forceskill.storage.models_criteria import ProgressionCriterion, ProgressionEvent

Cause = Literal["outcome", "criterion"]
PROFICIENT, RELAPSE = "proficient", "relapse"


def _stored(session: Session, subject_id: int, criterion_id: int) -> set[str]:
    return set(
        session.scalars(
            select(ProgressionEvent.kind).where(
                ProgressionEvent.subject_id == subject_id,
                ProgressionEvent.criterion_id == criterion_id,
            )
        )
    )


def _insert(session: Session, event: ProgressionEvent) -> bool:
    """Store one event unless a concurrent transaction stored it first; whether it was."""
    try:
        with session.begin_nested():
            session.add(event)
    except IntegrityError:
        return False
    return True


def record(
    session: Session, subject_ids: Sequence[int], criterion: ProgressionCriterion, cause: Cause
) -> list[ProgressionEvent]:
    """Store the proficiency and relapse of these subjects under ``criterion`` that their
    stored outcomes show and that are not stored yet, each with its xAPI statement; the new
    events."""
    added: list[ProgressionEvent] = []
    rows = progress.trial_rows(session, list(subject_ids))
    for subject_id, subject_rows in rows.items():
        pairs = progress.judged_pairs(subject_rows)
        if not pairs:
            continue
        tests = progress.sequence_tests(pairs, criterion)
        stored = _stored(session, subject_id, criterion.id)
        for kind, at in ((PROFICIENT, tests.proficient_at), (RELAPSE, tests.relapse_at)):
            if at is None or kind in stored:
                continue
            trial_row, _ = pairs[at - 1]
            event = ProgressionEvent(
                subject_id=subject_id,
                trial_id=trial_row.trial.id,
                criterion_id=criterion.id,
                kind=kind,
                number=at,
                cause=cause,
            )
            if not _insert(session, event):
                continue
            added.append(event)
            subject = session.get_one(Subject, subject_id)
            cusum = None
            if kind != PROFICIENT:
                cusum = float(tests.cusum_score[at - 1]), float(criterion.limits["cusum"]["limit"])
            xapi_events.progression_event(
                session, subject, trial_row.trial, event, criterion, cusum
            )
    return added
