"""Erasing a subject (issue 27 item 4): every table and the media store are searched afterwards
for the subject, their trials, their account and their names; a held subject is refused (409)
and nothing changes. SQLite with the folder store, PostgreSQL with a real S3 server (moto)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import JSON, String, Text, func, select
from sqlalchemy.orm import Session
from tests import tus_client as tus
from tests.media_clips import make_webm
from tests.s3_server import S3Server, s3_server  # noqa: F401 - the fixture
from tests.services.governance import rows

from forceskill.services.governance.erasure import ID_KEYS
from forceskill.settings import Settings
from forceskill.storage.base import Base
from forceskill.storage.models import AuditEntry, Rating, Subject, Trial, User
from forceskill.storage.models_media import TrialVideo

CODE_ONLY_NAME = "Zoë Quartermaine"
ERASE = "/api/v1/subjects/{}/erase"
HOLD = "/api/v1/subjects/{}/legal-hold"


@pytest.fixture
def settings(request: pytest.FixtureRequest, database_url: str, tmp_path: Path) -> Settings:
    """The folder store on SQLite, S3 (moto's server) on PostgreSQL."""
    common = {
        "database_url": database_url,
        "secret_key": "test-secret-key-" + "x" * 32,
        "login_attempts_per_minute": 5,
    }
    if database_url.startswith("sqlite"):
        return Settings(**common, media_dir=tmp_path / "media")
    server: S3Server = request.getfixturevalue("s3_server")
    return Settings(
        **common,
        media_store="s3",
        media_s3_bucket=server.new_bucket(),
        media_s3_endpoint_url=server.endpoint_url,
    )


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    return make_webm(tmp_path_factory.mktemp("clips") / "clip.webm", seconds=1.0).read_bytes()


@pytest.fixture
def recorded(app, session, world, as_admin, as_trainee, as_instructor, clip):  # type: ignore[no-untyped-def]
    """Both subjects with data in every table it reaches; S01's trainee has a distinctive
    name, a video, an upload in progress, and audit rows naming them."""
    world.trainee.display_name = CODE_ONLY_NAME
    made = rows.shared(session, world.cohort.id, world.instructor, ["S01", "S02"])
    for position, (subject, trial) in enumerate(
        [(world.subject, world.trial), (world.other_subject, world.other_trial)]
    ):
        rows.trial_data(session, trial, world.expert.id, world.instructor, made, position)
        rows.subject_data(session, subject.id, subject.code, made)
    session.commit()
    consent = as_trainee.put(
        f"/api/v1/subjects/{world.subject.id}/consent", json={"video": True, "research": True}
    )
    assert consent.status_code == 200
    done = tus.upload(as_trainee, clip, trial_id=world.trial.id, filetype="video/webm")
    assert done.status_code == 204, done.text
    started = tus.create(as_trainee, 1000, trial_id=world.trial.id, filetype="video/webm")
    assert tus.patch(as_trainee, started.headers["Location"], 0, b"z" * 10).status_code == 204
    renamed = as_admin.patch(f"/api/v1/subjects/{world.subject.id}", json={"force_alarm_n": 4.0})
    assert renamed.status_code == 200
    # someone else's rating comment names S01 and its trainee; it stays, without the names
    other = session.scalars(select(Rating).where(Rating.trial_id == world.other_trial.id)).one()
    other.comment = f"cleaner than s01's and {CODE_ONLY_NAME}'s cut"
    session.commit()
    return made


def _text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, ensure_ascii=False, default=str)


def _snapshot(session: Session) -> dict[str, list[tuple[Any, ...]]]:
    """Every row of every table, as text (what "nothing changed" compares)."""
    return {
        table.name: sorted(
            tuple(_text(v) for v in row) for row in session.execute(table.select()).all()
        )
        for table in Base.metadata.sorted_tables
    }


def _store_keys(store) -> set[str]:  # type: ignore[no-untyped-def]
    return {key for folder in ("videos/", "posters/") for key, _ in store.listing(folder)}


def test_erasing_removes_the_subject_from_every_table_and_the_store(
    app, session, world, recorded, as_admin
):
    store = app.state.media_store
    admin_id = world.admin.id
    subject_id, user_id, email = world.subject.id, world.trainee.id, world.trainee.email
    trial_ids = set(session.scalars(select(Trial.id).where(Trial.subject_id == subject_id)))
    video = session.get(TrialVideo, world.trial.id)
    assert video is not None and store.size(video.key) is not None
    video_keys = [video.key, video.poster_key]
    assert store.staged_uploads()
    other_before = {
        t.name: session.scalar(select(func.count()).select_from(t))
        for t in Base.metadata.sorted_tables
    }

    wrong = as_admin.post(ERASE.format(subject_id), json={"confirm_code": "S02"})
    assert wrong.status_code == 422 and wrong.json()["error"]["code"] == "confirmation_mismatch"
    response = as_admin.post(ERASE.format(subject_id), json={"confirm_code": "S01"})
    assert response.status_code == 200, response.text
    erased = response.json()
    assert erased["trials"] == 1 and erased["videos"] == 1 and erased["account"] is True
    assert erased["pending_statements"] == 1 and erased["campaign_ratings"] == 1
    session.expire_all()

    # no row refers to the subject, their trials or their account, through any foreign key
    targets = {"subject": {subject_id}, "trial": trial_ids, "user_account": {user_id}}
    for table in Base.metadata.sorted_tables:
        for column in table.columns:
            for fk in column.foreign_keys:
                ids = targets.get(fk.column.table.name)
                if ids and fk.column.name == "id":
                    found = session.scalars(select(column).where(column.in_(ids))).all()
                    assert found == [], f"{table.name}.{column.name} still refers to {found}"
    # ... nor through an audit row's entity or the ids in its details
    entities = {"subject": {subject_id}, "trial": trial_ids, "user": {user_id}}
    for row in session.scalars(select(AuditEntry)):
        assert row.entity_id not in entities.get(row.entity, set()), (row.action, row.entity)
        for key, kind in ID_KEYS.items():
            value = row.details.get(key)
            values = value if isinstance(value, list) else [value]
            assert not set(values) & entities[kind], (row.action, row.details)
    # no text or JSON column of any table names them
    names = [re.compile(rf"(?<![0-9a-z]){re.escape(n)}(?![0-9a-z])", re.I)
             for n in ("S01", email, CODE_ONLY_NAME)]  # fmt: skip
    for table in Base.metadata.sorted_tables:
        for column in table.columns:
            if not isinstance(column.type, String | Text | JSON):
                continue
            for value in session.scalars(select(column).where(column.is_not(None))):
                text = (
                    json.dumps(value, ensure_ascii=False) if not isinstance(value, str) else value
                )
                hits = [p.pattern for p in names if p.search(text)]
                assert hits == [], f"{table.name}.{column.name} names {hits}: {text[:200]}"
    # the audit keeps that it happened, by whom, and nothing of what
    row = session.scalars(select(AuditEntry).where(AuditEntry.action == "erase_subject")).one()
    assert row.user_id == admin_id and row.entity_id is None and row.details["trials"] == 1
    # the media store holds no byte of theirs: video, poster, staged parts
    assert [store.size(key) for key in video_keys] == [None, None]
    assert _store_keys(store) == set() and store.staged_uploads() == set()
    # the other subject keeps everything of theirs
    assert session.get(Subject, world.other_subject.id) is not None
    assert session.get(User, world.other_trainee.id) is not None
    kept = session.scalars(select(Rating).where(Rating.trial_id == world.other_trial.id)).one()
    assert kept.comment.startswith("cleaner than erased-") and "S02" in json.dumps(
        session.get(type(recorded.reference), recorded.reference.id).data
    )
    for table in ("incision", "stream_chunk", "model_fit", "campaign_item", "xapi_statement"):
        after = session.scalar(select(func.count()).select_from(Base.metadata.tables[table]))
        assert 0 < after < other_before[table], table


def test_a_held_subject_is_not_erased_and_nothing_changes(
    app, session, world, recorded, as_admin, as_instructor
):
    store = app.state.media_store
    url = HOLD.format(world.subject.id)
    assert as_instructor.put(url, json={"reason": "inquiry"}).status_code == 403
    assert as_admin.put(url, json={"reason": ""}).status_code == 422
    held = as_admin.put(url, json={"reason": "inquiry 2026-14"})
    assert held.status_code == 200 and held.json()["held"] is True
    listed = as_admin.get("/api/v1/legal-holds").json()
    assert [(h["subject_id"], h["reason"]) for h in listed] == [
        (world.subject.id, "inquiry 2026-14")
    ]
    assert as_instructor.get("/api/v1/legal-holds").status_code == 403
    session.expire_all()
    before, keys = _snapshot(session), _store_keys(store)

    refused = as_admin.post(ERASE.format(world.subject.id), json={"confirm_code": "S01"})
    assert refused.status_code == 409 and refused.json()["error"]["code"] == "legal_hold"
    session.expire_all()
    assert _snapshot(session) == before and _store_keys(store) == keys and keys

    assert as_admin.delete(url).json()["held"] is False
    assert as_admin.get("/api/v1/legal-holds").json() == []
    erased = as_admin.post(ERASE.format(world.subject.id), json={"confirm_code": "S01"})
    assert erased.status_code == 200


def test_only_admins_erase_and_the_body_is_bounded(world, as_instructor, as_admin):
    url = ERASE.format(world.subject.id)
    assert as_instructor.post(url, json={"confirm_code": "S01"}).status_code == 403
    for body in ({}, {"confirm_code": ""}, {"confirm_code": "S01", "extra": 1},
                 {"confirm_code": "x" * 65}, {"confirm_code": 1}):  # fmt: skip
        assert as_admin.post(url, json=body).status_code == 422, body
    assert as_admin.post(ERASE.format(10**6), json={"confirm_code": "S01"}).status_code == 404
