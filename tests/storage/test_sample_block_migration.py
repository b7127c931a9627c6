"""Migration 0018 on a database holding stream chunks: JSON rows become one block a chunk, and
back on downgrade, samples unchanged."""

from __future__ import annotations

import json

import pytest
from alembic import command
from sqlalchemy import select, text
from sqlalchemy.orm import Session
from tests.conftest import new_database_url

from forceskill.instrument.sample_block import decode_block
from forceskill.storage.engine import make_engine
from forceskill.storage.migrate import alembic_config, upgrade
from forceskill.storage.models import Cohort, StreamChunk, Subject, SubjectRole, Trial, TrialStatus

ROWS = [[10, None, 1, 2, 0], [11, 5_000, 2**28 - 1, 7, 0x10], [13, 2**40, 3, 4, 0]]


@pytest.mark.parametrize("kind", ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_stored_json_rows_become_blocks_and_back(kind, tmp_path):
    url = new_database_url(kind, tmp_path)
    engine = None
    try:
        upgrade(url, "0017")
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
                status=TrialStatus.RECORDING,
                sample_rate_hz=30.0,
                reference_force_n=10.0,
            )
            session.add(trial)
            session.flush()
            samples = json.dumps({"columns": ["seq", "t_us", "active", "reference", "errors"],
                                  "rows": ROWS})  # fmt: skip
            session.execute(
                text(
                    "INSERT INTO stream_chunk (trial_id, stream_id, first_seq, n_samples, "
                    "samples, received_at) VALUES (:t, 's', 10, 3, :samples, CURRENT_TIMESTAMP)"
                ),
                {"t": trial.id, "samples": samples},
            )
            session.commit()
        engine.dispose()

        upgrade(url)
        with Session(engine) as session:
            chunk = session.scalars(select(StreamChunk)).one()
            assert (chunk.first_seq, chunk.last_seq, chunk.n_samples) == (10, 13, 3)
            assert decode_block(chunk.block).rows() == ROWS
        engine.dispose()

        command.downgrade(alembic_config(url), "0017")
        with engine.connect() as connection:
            stored = connection.execute(text("SELECT samples FROM stream_chunk")).scalar_one()
        assert (json.loads(stored) if isinstance(stored, str) else stored)["rows"] == ROWS
    finally:
        if engine is not None:
            engine.dispose()
        if kind == "postgres":
            from tests.conftest import _drop_postgres_database

            _drop_postgres_database(url)
