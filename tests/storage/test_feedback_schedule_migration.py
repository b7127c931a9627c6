"""Migration 0010 on a database holding trials: the schedule tables come and go, trials stay."""

from __future__ import annotations

import pytest
from alembic import command
from sqlalchemy import inspect
from sqlalchemy.orm import Session
from tests.conftest import new_database_url

from forceskill.storage.engine import make_engine
from forceskill.storage.migrate import alembic_config, current, upgrade
from forceskill.storage.models import Cohort, Subject, SubjectRole, Trial, TrialStatus
from forceskill.storage.models_progression import FeedbackKind, ScheduleSource, TrialFeedback

TABLES = {"cohort_feedback_schedule", "subject_feedback_schedule", "trial_feedback"}


@pytest.mark.parametrize("kind", ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_feedback_schedules_upgrade_and_downgrade_keeping_trials(kind, tmp_path):
    url = new_database_url(kind, tmp_path)
    engine = None
    try:
        upgrade(url, "0009")
        engine = make_engine(url)
        with Session(engine) as session:
            cohort = Cohort(name="Cohort one")
            session.add(cohort)
            session.flush()
            subject = Subject(code="S01", cohort_id=cohort.id, role=SubjectRole.STUDENT)
            session.add(subject)
            session.flush()
            trial = Trial(
                label="T1",
                subject_id=subject.id,
                attempt=1,
                status=TrialStatus.COMPLETE,
                sample_rate_hz=30.0,
                reference_force_n=10.0,
            )
            session.add(trial)
            session.commit()
            trial_id = trial.id
        engine.dispose()

        upgrade(url)
        assert set(inspect(engine).get_table_names()) >= TABLES
        with Session(engine) as session:
            session.add(
                TrialFeedback(
                    trial_id=trial_id, kind=FeedbackKind.NONE, source=ScheduleSource.SUBJECT
                )
            )
            session.commit()
        engine.dispose()

        command.downgrade(alembic_config(url), "0009")
        assert current(url) == "0009"
        assert not TABLES & set(inspect(engine).get_table_names())
        with Session(engine) as session:
            assert session.get(Trial, trial_id).label == "T1"
        engine.dispose()
        upgrade(url)  # and up again
        assert set(inspect(engine).get_table_names()) >= TABLES
    finally:
        if engine is not None:
            engine.dispose()
        if kind == "postgres":
            from tests.conftest import _drop_postgres_database

            _drop_postgres_database(url)
