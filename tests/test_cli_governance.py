"""`forceskill erase` on a real, migrated SQLite file: refused with nothing changed for a
wrong confirmation, a non-admin or an unknown code; otherwise the subject is erased through the
audited service."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from sqlalchemy import func, select

from forceskill.cli import main
from forceskill.storage.engine import make_engine, make_session_factory, transaction
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import AuditEntry, Subject, Trial, User, UserRole
from tests import factories


@pytest.fixture
def site(tmp_path: Path) -> Path:
    path = tmp_path / "site.db"  # its media store: the folder beside it
    upgrade(f"sqlite:///{path}")
    with transaction(make_session_factory(make_engine(f"sqlite:///{path}"))) as session:
        factories.build_world(session)
    return path


def _counts(path: Path) -> tuple[int, int, int]:
    factory = make_session_factory(make_engine(f"sqlite:///{path}"))
    with factory() as session:
        return tuple(
            session.scalar(select(func.count()).select_from(model))
            for model in (Subject, Trial, AuditEntry)
        )


def test_erase_subject_from_the_command_line(site: Path, capsys: pytest.CaptureFixture[str]):
    def run(*args: str) -> int:
        return main(["erase", *args, "--database", str(site)])

    before = _counts(site)
    assert run("S01", "--confirm", "S02", "--as", "admin@test.local") == 1
    assert run("S01", "--confirm", "S01", "--as", "instructor@test.local") == 1
    assert run("S99", "--confirm", "S99", "--as", "admin@test.local") == 1
    assert _counts(site) == before
    capsys.readouterr()
    assert run("S01", "--confirm", "S01", "--as", "admin@test.local") == 0
    erased = json.loads(capsys.readouterr().out)
    assert erased["trials"] == 1 and erased["account"] is True
    subjects, trials, _ = _counts(site)
    assert (subjects, trials) == (before[0] - 1, before[1] - 1)
    factory = make_session_factory(make_engine(f"sqlite:///{site}"))
    with factory() as session:
        assert session.scalar(select(User).where(User.email == "trainee@test.local")) is None
        row = session.scalars(select(AuditEntry).where(AuditEntry.action == "erase_subject")).one()
        admin = session.scalar(select(User.id).where(User.role == UserRole.ADMIN))
        assert row.user_id == admin and row.entity_id is None
