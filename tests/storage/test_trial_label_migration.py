"""Migration 0009 on a database holding trials: labels become unique per subject only."""

from __future__ import annotations

import pytest
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session
from tests.conftest import new_database_url

from forceskill.storage.engine import make_engine
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import Cohort, Subject, SubjectRole, Trial, TrialStatus


def _trial(subject: Subject, attempt: int, label: str) -> Trial:
    return Trial(
        label=label,
        subject_id=subject.id,
        attempt=attempt,
        status=TrialStatus.RECORDING,
        sample_rate_hz=30.0,
        reference_force_n=10.0,
    )


@pytest.mark.parametrize("kind", ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_upgrading_a_database_with_trials_lets_two_subjects_share_a_label(kind, tmp_path):
    url = new_database_url(kind, tmp_path)
    engine = None
    try:
        upgrade(url, "0008")
        engine = make_engine(url)
        with Session(engine) as session:
            cohort = Cohort(name="Cohort one")
            session.add(cohort)
            session.flush()
            first, second = (
                Subject(code=code, cohort_id=cohort.id, role=SubjectRole.STUDENT)
                for code in ("S01", "S02")
            )
            session.add_all([first, second])
            session.flush()
            session.add(_trial(first, 1, "T1"))
            session.commit()
            first_id, second_id = first.id, second.id
        engine.dispose()

        upgrade(url)
        with Session(engine) as session:
            first, second = session.get_one(Subject, first_id), session.get_one(Subject, second_id)
            assert [t.label for t in first.trials] == ["T1"]
            session.add(_trial(second, 1, "T1"))
            session.commit()
            session.add(_trial(first, 2, "T1"))
            with pytest.raises(IntegrityError):
                session.commit()
    finally:
        if engine is not None:
            engine.dispose()
        if kind == "postgres":
            from tests.conftest import _drop_postgres_database

            _drop_postgres_database(url)
