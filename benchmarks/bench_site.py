"""The benchmarks' site, seeded straight into the database under test: a trainee with an API
token and their recording trials (30 Hz, 10 N reference), and fresh PostgreSQL databases."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import date

import psycopg
from sqlalchemy.orm import Session

from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.security import hash_password
from forceskill.services.accounts.users import create_token
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import (
    Cohort,
    Subject,
    SubjectRole,
    Trial,
    TrialStatus,
    User,
    UserRole,
)

POSTGRES = os.environ.get("FORCESKILL_BENCH_POSTGRES_URL", "postgresql://postgres@127.0.0.1:5432")


@dataclass(frozen=True)
class BenchTrainee:
    """The trainee's subject and an API token of theirs."""

    subject_id: int
    token: str


def seed_trainee(session: Session, secret: str, scopes: Sequence[str]) -> BenchTrainee:
    """A cohort, a trainee account (subject B01) and a token with ``scopes``; committed."""
    cohort = Cohort(name="bench")
    user = User(
        email="t@bench",
        display_name="t",
        role=UserRole.TRAINEE,
        password_hash=hash_password("x" * 12),
    )
    session.add_all([cohort, user])
    session.flush()
    subject = Subject(code="B01", cohort_id=cohort.id, role=SubjectRole.STUDENT, user_id=user.id)
    session.add(subject)
    principal = Principal(user, ROLE_SCOPES[UserRole.TRAINEE], "session")
    token = create_token(session, secret, principal, name="bench", scopes=list(scopes))
    session.commit()
    return BenchTrainee(subject.id, token.token)


def add_recording_trials(session: Session, subject_id: int, attempts: range) -> list[int]:
    """A recording trial (30 Hz, 10 N reference) per attempt number; committed, their ids."""
    trials = [
        Trial(
            label=f"B01-{attempt}",
            subject_id=subject_id,
            attempt=attempt,
            performed_on=date.today(),
            status=TrialStatus.RECORDING,
            sample_rate_hz=30.0,
            reference_force_n=10.0,
        )
        for attempt in attempts
    ]
    session.add_all(trials)
    session.commit()
    return [trial.id for trial in trials]


@contextmanager
def fresh_postgres_database() -> Iterator[str]:
    """A fresh PostgreSQL database migrated to head (its SQLAlchemy URL), dropped afterwards."""
    name = f"forceskill_bench_{uuid.uuid4().hex[:10]}"
    with psycopg.connect(f"{POSTGRES}/postgres", autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    try:
        url = f"{POSTGRES.replace('postgresql://', 'postgresql+psycopg://')}/{name}"
        upgrade(url)
        yield url
    finally:
        with psycopg.connect(f"{POSTGRES}/postgres", autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
