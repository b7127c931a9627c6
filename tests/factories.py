"""Row factories for tests: a small world of accounts, cohorts, subjects and trials."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import date

from argon2 import PasswordHasher
from sqlalchemy.orm import Session

from forceskill.services.catalog.trials import excision_of, side_of
from forceskill.storage.models import (
    Cohort,
    CohortInstructor,
    Expert,
    Incision,
    Subject,
    SubjectRole,
    Trial,
    TrialStatus,
    User,
    UserRole,
)

PASSWORD = "correct horse battery"
# argon2id at its lightest cost: the service verifies a hash with the cost the hash itself
# records, so every login of these accounts runs the real verification path (argon2id, the
# service's hasher) in about a millisecond instead of the service's full cost (0.1-0.5 s per
# login, paid by hundreds of tests); accounts created through the service keep the full cost.
_HASH = PasswordHasher(time_cost=1, memory_cost=8, parallelism=1).hash(PASSWORD)


def user(session: Session, email: str, role: UserRole) -> User:
    row = User(email=email, display_name=email.split("@")[0], role=role, password_hash=_HASH)
    session.add(row)
    session.flush()
    return row


def trial(session: Session, subject: Subject, attempt: int, n_incisions: int = 3) -> Trial:
    row = Trial(
        label=f"{subject.code}-{attempt}",
        subject_id=subject.id,
        attempt=attempt,
        performed_on=date(2026, 1, attempt),
        status=TrialStatus.COMPLETE,
        sample_rate_hz=30.0,
        reference_force_n=10.0,
        calibrated=True,
    )
    for index in range(1, n_incisions + 1):
        force = [0.1 * index * (k % 7) for k in range(40)]
        row.incisions.append(
            Incision(
                index=index,
                excision_number=excision_of(index),
                side=side_of(index),
                sample_rate_hz=30.0,
                force_n=force,
                force_normalised=[f / 10.0 for f in force],
            )
        )
    session.add(row)
    session.flush()
    return row


def recording_trial(
    session: Session, subject_id: int, label: str = "S01-live", attempt: int = 2, **fields: object
) -> Trial:
    """A trial being recorded (30 Hz, 10 N reference, no incisions yet), flushed."""
    row = Trial(
        label=label,
        subject_id=subject_id,
        attempt=attempt,
        performed_on=date(2026, 2, 1),
        status=TrialStatus.RECORDING,
        sample_rate_hz=30.0,
        reference_force_n=10.0,
        **fields,
    )
    session.add(row)
    session.flush()
    return row


@dataclass
class World:
    admin: User
    instructor: User
    trainee: User
    other_trainee: User
    cohort: Cohort
    other_cohort: Cohort
    subject: Subject
    other_subject: Subject
    trial: Trial
    other_trial: Trial
    expert: Expert


def build_world(session: Session) -> World:
    admin = user(session, "admin@test.local", UserRole.ADMIN)
    instructor = user(session, "instructor@test.local", UserRole.INSTRUCTOR)
    trainee = user(session, "trainee@test.local", UserRole.TRAINEE)
    other_trainee = user(session, "other@test.local", UserRole.TRAINEE)
    cohort = Cohort(name="Cohort one")
    other_cohort = Cohort(name="Cohort two")
    session.add_all([cohort, other_cohort])
    session.flush()
    session.add(CohortInstructor(cohort_id=cohort.id, user_id=instructor.id))
    subject = Subject(code="S01", cohort_id=cohort.id, role=SubjectRole.STUDENT, user_id=trainee.id)
    other_subject = Subject(
        code="S02", cohort_id=other_cohort.id, role=SubjectRole.STUDENT, user_id=other_trainee.id
    )
    session.add_all([subject, other_subject])
    expert = Expert(code="X", name="Expert X")
    session.add(expert)
    session.flush()
    return World(
        admin=admin,
        instructor=instructor,
        trainee=trainee,
        other_trainee=other_trainee,
        cohort=cohort,
        other_cohort=other_cohort,
        subject=subject,
        other_subject=other_subject,
        trial=trial(session, subject, 1),
        other_trial=trial(session, other_subject, 1),
        expert=expert,
    )
