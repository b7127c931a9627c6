"""Issue 22: a tare asked for under load or while the force moves is refused and changes
nothing; one at rest is applied, also to correct a zero taken under load."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker
from tests import factories
from tests.services.ingest.test_ingest_pipeline import (
    BASE,
    PAUSE,
    post,
    recording_trial,
    reference_rows,
    stored_profiles,
    trainee,
)

from forceskill.services.ingest import IngestRegistry, tare
from forceskill.services.ingest.live import LiveHub
from forceskill.services.ingest.pipeline import TareRefused
from forceskill.storage.models import AuditEntry
from forceskill.storage.models_ingest import IngestStream


@pytest.fixture
def registries(db: sessionmaker[Session]) -> Iterator[Callable[..., IngestRegistry]]:
    """New registries, closed after the test."""
    made: list[IngestRegistry] = []

    def make() -> IngestRegistry:
        made.append(IngestRegistry(db, LiveHub()))
        return made[-1]

    yield make
    for registry in made:
        registry.close(timeout=60)


def stream_row(db):  # type: ignore[no-untyped-def]
    with db() as session:
        return session.scalar(select(IngestStream))


def tare_audits(db) -> int:  # type: ignore[no-untyped-def]
    with db() as session:
        return len(session.scalars(select(AuditEntry).where(AuditEntry.action == "tare")).all())


def test_a_tare_mid_cut_is_refused_and_the_trial_still_finds_its_twelve_incisions(
    db, world: factories.World, registries
) -> None:
    trial = recording_trial(db, world, calibrated=False)
    registry = registries()
    rows, force = reference_rows(sensitivity=3752.0)
    loaded = int(np.argmax(force > 2.0)) + 15  # half a second into the first cut's load
    post(registry, trainee(world), trial.id, rows[:loaded])
    stream = stream_row(db)
    with pytest.raises(TareRefused) as refused:
        tare(registry, trainee(world), stream.id)
    assert refused.value.status_code == 409 and refused.value.code == "tare_refused"
    assert "pressed" in refused.value.details["reasons"]
    assert refused.value.details["force_n"] > 1.0
    assert "lift the scalpel" in refused.value.message
    assert stream_row(db).settings.get("tare_seqs", []) == [] and tare_audits(db) == 0

    post(registry, trainee(world), trial.id, rows[loaded:])
    assert len(stored_profiles(db, trial.id)) == 12


def test_a_tare_at_rest_is_applied_and_audited(db, world: factories.World, registries) -> None:
    trial = recording_trial(db, world, calibrated=False)
    registry = registries()
    rows, _ = reference_rows(sensitivity=3752.0)
    post(registry, trainee(world), trial.id, rows[: PAUSE - 20])  # still at rest
    status = tare(registry, trainee(world), stream_row(db).id)
    assert status.stream.settings["tare_seqs"] == [PAUSE - 20] and tare_audits(db) == 1


def test_a_zero_taken_under_load_can_be_retaken_at_rest(
    db, world: factories.World, registries
) -> None:
    """The stream's first window is the one tare not judged in advance: if the blade was
    pressed there, rest then reads far below zero (the trace's -4.17 N of issue 22), and a
    tare at rest is allowed and zeroes it."""
    trial = recording_trial(db, world, calibrated=False)
    registry = registries()
    pressed = [[k, k * 33_333, BASE + 15_646, BASE // 2, 0] for k in range(30)]  # 4.17 N
    rest = [[k, k * 33_333, BASE, BASE // 2, 0] for k in range(30, 90)]
    post(registry, trainee(world), trial.id, pressed + rest)
    pipeline = registry.pipeline("bridge-test")
    assert pipeline is not None and pipeline._recent[-1][1] == pytest.approx(-4.17, abs=0.01)
    tare(registry, trainee(world), stream_row(db).id)
    post(
        registry,
        trainee(world),
        trial.id,
        [[k, k * 33_333, BASE, BASE // 2, 0] for k in range(90, 150)],
    )
    assert pipeline._recent[-1][1] == pytest.approx(0.0, abs=1e-6)
