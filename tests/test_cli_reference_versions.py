"""`forceskill reference versions | activate` on a real, migrated SQLite file: the stored
versions listed, one activated through the audited service, bad requests refused with nothing
changed, and GET /api/v1/reference naming the active version."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from forceskill.api.app import create_app
from forceskill.cli import main
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.users import create_token
from forceskill.services.assessment import fitting, reference_versions
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.settings import Settings
from forceskill.storage.engine import (
    make_engine,
    make_session_factory,
    read_transaction,
    transaction,
)
from forceskill.storage.models import AuditEntry, ReferenceModel, User, UserRole
from tests import factories
from tests.databases import new_migrated_sqlite
from tests.services.test_reference_versions import count, run_job

ADMIN = "cli-admin@test.local"
INSTRUCTOR = "cli-instructor@test.local"
SECRET = "reference-cli-test-secret-" + "x" * 32


@dataclass(frozen=True)
class Site:
    """A site database with the shipped version (active) and a site-built one (newer)."""

    path: Path
    factory: sessionmaker[Session]
    admin_id: int
    shipped: ReferenceModel
    built: ReferenceModel

    def cli(self, *args: str) -> int:
        return main(["reference", *args, "--database", str(self.path)])

    def state(self) -> tuple[list[tuple[int, bool]], int]:
        """Every version's active flag and the number of audit rows."""
        with read_transaction(self.factory) as session:
            flags = session.execute(
                select(ReferenceModel.id, ReferenceModel.is_active).order_by(ReferenceModel.id)
            )
            return [tuple(f) for f in flags], count(session, AuditEntry)


@pytest.fixture
def site(tmp_path: Path) -> Iterator[Site]:
    path = tmp_path / "site.db"
    new_migrated_sqlite(f"sqlite:///{path}")
    engine = make_engine(f"sqlite:///{path}")
    factory = make_session_factory(engine)
    with transaction(factory) as session:
        admin = factories.user(session, ADMIN, UserRole.ADMIN)
        factories.user(session, INSTRUCTOR, UserRole.INSTRUCTOR)
        cohort_id = import_reference(session, None, reference_force_n=10.0).cohort_id
        shipped = fitting.active_reference(session)
        principal = Principal(admin, ROLE_SCOPES[UserRole.ADMIN], "session")
        job = reference_versions.request_build(
            session, principal, name="Site v1", cohort_ids=[cohort_id]
        )
    with read_transaction(factory) as session:
        result, _ = run_job(session, factory, job)
        built = session.get_one(ReferenceModel, result["reference_id"])
    yield Site(path, factory, admin.id, shipped, built)
    engine.dispose()


def test_versions_lists_every_version_newest_first_with_the_active_one_marked(site, capsys):
    assert site.cli("versions", "--as", ADMIN) == 0
    header, *rows = capsys.readouterr().out.splitlines()
    assert header.split() == ["id", "name", "version", "trials", "created", "(UTC)"]
    assert len(rows) == 2
    newest, oldest = rows
    assert newest.split()[0] == str(site.built.id) and "Site v1" in newest
    assert site.built.version.removeprefix("reference-")[:12] in newest
    assert newest.split()[-3] == "17" and not newest.endswith("ACTIVE")
    assert oldest.startswith(f"{site.shipped.id:>4}  {fitting.SHIPPED_NAME}")
    assert " 18  " in oldest and oldest.endswith("ACTIVE")

    assert site.cli("versions", "--as", ADMIN, "--json") == 0
    listed = json.loads(capsys.readouterr().out)
    assert [(v["id"], v["name"], v["is_active"], v["n_trials"], v["source"]) for v in listed] == [
        (site.built.id, "Site v1", False, 17, "site"),
        (site.shipped.id, fitting.SHIPPED_NAME, True, 18, "shipped"),
    ]
    assert [v["version"] for v in listed] == [site.built.version, site.shipped.version]


def test_activate_goes_through_the_audited_service_as_the_named_admin(site, capsys):
    audits = site.state()[1]
    assert site.cli("activate", str(site.built.id), "--as", ADMIN) == 0
    out = capsys.readouterr().out
    assert out == f"Site v1 (id {site.built.id}, {site.built.version}) is now active\n"
    assert site.state() == (
        [(site.shipped.id, False), (site.built.id, True)],
        audits + 1,
    )
    with read_transaction(site.factory) as session:
        entry = session.scalars(select(AuditEntry).order_by(AuditEntry.id.desc())).first()
        assert (entry.action, entry.entity, entry.entity_id, entry.user_id) == (
            "activate",
            "reference_model",
            site.built.id,
            site.admin_id,
        )
        assert entry.details == {"version": site.built.version, "previous": site.shipped.version}
        assert fitting.active_reference(session).id == site.built.id
    assert site.cli("versions", "--as", ADMIN) == 0
    rows = capsys.readouterr().out.splitlines()[1:]
    assert rows[0].endswith("ACTIVE") and not rows[1].endswith("ACTIVE")

    assert site.cli("activate", str(site.built.id), "--as", ADMIN) == 0  # again: no change
    assert capsys.readouterr().out.endswith("was already active\n")
    assert site.state()[1] == audits + 1


def test_unknown_ids_and_non_admins_are_refused_with_nothing_changed(site, capsys):
    before = site.state()
    refusals = {
        ("activate", "999999", "--as", ADMIN): "no reference version with id 999999",
        ("activate", str(site.built.id), "--as", INSTRUCTOR): "is not an active admin account",
        ("activate", str(site.built.id), "--as", "nobody@test.local"): "not an active admin",
        ("versions", "--as", INSTRUCTOR): "is not an active admin account",
        ("versions", "--as", "x" * 300): "is not an active admin account",
    }
    for args, message in refusals.items():
        assert site.cli(*args) == 1, args
        answer = capsys.readouterr()
        assert message in answer.err and answer.out == "", args
        assert "Traceback" not in answer.err
    for bad in ("0", "-1", "abc", str(2**63)):
        with pytest.raises(SystemExit) as usage:
            site.cli("activate", bad, "--as", ADMIN)
        assert usage.value.code == 2
        assert "must be a whole number from 1 to" in capsys.readouterr().err
    assert site.state() == before


def test_get_reference_names_the_active_version(site):
    app = create_app(Settings(database_url=f"sqlite:///{site.path}", secret_key=SECRET))
    with transaction(app.state.session_factory) as session:
        admin = session.get_one(User, site.admin_id)
        principal = Principal(admin, ROLE_SCOPES[UserRole.ADMIN], "session")
        token = create_token(session, SECRET, principal, name="reads", scopes=["read"]).token
    try:
        with TestClient(app, headers={"Authorization": f"Bearer {token}"}) as client:
            shipped = client.get("/api/v1/reference").json()
            assert site.cli("activate", str(site.built.id), "--as", ADMIN) == 0
            built = client.get("/api/v1/reference").json()
    finally:
        app.state.engine.dispose()
    assert (shipped["id"], shipped["name"], shipped["is_shipped"], shipped["version"]) == (
        site.shipped.id,
        fitting.SHIPPED_NAME,
        True,
        site.shipped.version,
    )
    assert (built["id"], built["name"], built["is_shipped"], built["version"]) == (
        site.built.id,
        "Site v1",
        False,
        site.built.version,
    )
    assert len(shipped["labels"]) == 18 and len(built["labels"]) == 17
    assert built["predictors"] and built["fit_settings"] == shipped["fit_settings"]
