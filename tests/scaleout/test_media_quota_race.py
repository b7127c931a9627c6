"""The site's video quota holds when two processes create uploads at once (issue 25 item 3):
on PostgreSQL each creation reads the site's total before inserting, so without a lock two
simultaneous creations both fit a quota only one of them fits. Two real connections to one
fresh database: the second creation must wait for the first to commit, then see it, and 413."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import Engine, func, select, text
from sqlalchemy.orm import Session, sessionmaker
from tests import factories
from tests.scaleout.servers import postgres_database

from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.errors import PayloadTooLarge
from forceskill.services.media import uploads
from forceskill.settings import Settings
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.models import User, UserRole
from forceskill.storage.models_media import MediaUpload, SubjectConsent

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(300)]

QUOTA = 1_000_000
WAITING = text("SELECT count(*) FROM pg_locks WHERE locktype = 'advisory' AND NOT granted")


@pytest.fixture
def site(tmp_path: Path) -> Iterator[tuple[sessionmaker[Session], Settings, int, int]]:
    with postgres_database() as url:
        engine: Engine = make_engine(url)
        factory = make_session_factory(engine)
        with factory() as session:
            world = factories.build_world(session)
            session.add(SubjectConsent(subject_id=world.subject.id, video=True, research=False))
            session.commit()
            ids = (world.trainee.id, world.trial.id)
        settings = Settings(
            database_url=url,
            secret_key="test-secret-key-" + "x" * 32,
            media_dir=tmp_path / "media",
            media_max_file_bytes=QUOTA,
            media_quota_bytes=QUOTA,
        )
        yield factory, settings, *ids
        engine.dispose()


def _create(session: Session, settings: Settings, trainee_id: int, trial_id: int) -> None:

    principal = Principal(session.get_one(User, trainee_id), ROLE_SCOPES[UserRole.TRAINEE], "x")
    metadata = uploads.UploadMetadata(trial_id, "video/webm", None, None)
    uploads.create_upload(session, principal, settings, length=QUOTA * 3 // 4, metadata=metadata)


def test_a_creation_waits_for_the_one_in_flight_and_then_sees_the_quota_full(site):
    factory, settings, trainee_id, trial_id = site
    first = factory()
    _create(first, settings, trainee_id, trial_id)  # holds the quota lock, not yet committed
    outcome: list[BaseException | None] = []

    def second() -> None:
        with factory() as session:
            try:
                _create(session, settings, trainee_id, trial_id)
                session.commit()
                outcome.append(None)
            except BaseException as error:  # the outcome is what the test checks
                session.rollback()
                outcome.append(error)

    worker = threading.Thread(target=second)
    worker.start()
    with factory() as watcher:  # the second creation is either waiting on the lock or done
        while not outcome and not watcher.scalar(WAITING):
            watcher.rollback()
            time.sleep(0.01)
    assert not outcome, f"the second creation did not wait: {outcome}"
    first.commit()
    first.close()
    worker.join(timeout=120)
    assert len(outcome) == 1 and isinstance(outcome[0], PayloadTooLarge), outcome
    with factory() as session:
        assert session.scalar(select(func.count()).select_from(MediaUpload)) == 1
