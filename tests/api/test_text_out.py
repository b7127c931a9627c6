# ruff: noqa: E501 - the case table reads best one case per line
"""Issue 21 rows 3 and 10: text leaving as CSV cannot start a formula, and text coming in
refuses control characters (a NUL included, with a message saying so on both databases)."""

from __future__ import annotations

import base64
import csv
import io
import json

import pytest
from fastapi import APIRouter
from sqlalchemy import text
from tests.api.test_bad_input import assert_error, snapshot

from forceskill.api.deps import DbSession
from forceskill.storage.models import Trial

FORMULAS = ("=1+1", "+1", "-1+2", "@SUM(A1)", "\tx", '=HYPERLINK("https://evil.example")')


def _csv_rows(response) -> list[dict[str, str]]:  # type: ignore[no-untyped-def]
    assert response.status_code == 200, response.text
    assert response.headers["content-type"].startswith("text/csv")
    return list(csv.DictReader(io.StringIO(response.text)))


def test_trial_and_cohort_csv_cells_cannot_start_a_formula(as_instructor, world, session):
    # stored directly: "\tx" is not a label the API accepts (a control character)
    for label in FORMULAS:
        session.get(Trial, world.trial.id).label = label
        session.commit()
        response = as_instructor.get(f"/api/v1/trials/{world.trial.id}/export?format=csv")
        cells = {row["trial"] for row in _csv_rows(response)}
        assert cells == {"'" + label}, label
    cohort = _csv_rows(as_instructor.get(f"/api/v1/cohorts/{world.cohort.id}/export?format=csv"))
    assert {row["trial"] for row in cohort} == {"'" + FORMULAS[-1]}


def test_csv_numbers_stay_numbers(as_trainee, world):
    upload = {"unit": "newton", "profiles": [[0.5, -0.25, 1.0, -1e-05]]}
    assert (
        as_trainee.put(f"/api/v1/trials/{world.trial.id}/incisions", json=upload).status_code == 200
    )
    rows = _csv_rows(as_trainee.get(f"/api/v1/trials/{world.trial.id}/export?format=csv"))
    assert [row["force_n"] for row in rows] == ["0.5", "-0.25", "1.0", "-1e-05"]
    assert all(float(row["force_normalised"]) == float(row["force_n"]) / 10.0 for row in rows)


BAD_TEXT = [
    # (case, method, url, body, field): each value carries a control character the field refuses
    ("trial label CRLF header", "post", "/api/v1/trials", {"subject_id": "SUBJECT", "label": "a\r\nSet-Cookie: x=1"}, "label"),
    ("trial label tab", "post", "/api/v1/trials", {"subject_id": "SUBJECT", "label": "a\tb"}, "label"),
    ("trial notes NUL", "post", "/api/v1/trials", {"subject_id": "SUBJECT", "notes": "a\x00b"}, "notes"),
    ("trial notes CR", "patch", "TRIAL_URL", {"notes": "a\rb"}, "notes"),
    ("trial notes escape", "patch", "TRIAL_URL", {"notes": "\x1b[31mred"}, "notes"),
    ("cohort name DEL", "post", "/api/v1/cohorts", {"name": "a\x7fb"}, "name"),
    ("cohort description C1", "post", "/api/v1/cohorts", {"name": "fine", "description": "a\x85b"}, "description"),
    ("expert name newline", "post", "/api/v1/experts", {"code": "Y", "name": "a\nb"}, "name"),
    ("expert rename NUL", "patch", "EXPERT_URL", {"name": "a\x00"}, "name"),
    ("instrument name", "post", "/api/v1/instruments", {"serial": "I-1", "name": "a\x0bb"}, "name"),
    ("instrument description NUL", "patch", "INSTRUMENT_URL", {"description": "\x00"}, "description"),
    ("rating comment NUL", "post", "/api/v1/ratings", {"expert_id": "EXPERT", "trial_id": "TRIAL", "score": 1, "comment": "\x00"}, "comment"),
    ("user display name", "post", "/api/v1/users", {"email": "n@x.test", "display_name": "a\x08b", "role": "trainee", "password": "a long enough password 1"}, "display_name"),
    ("user email NUL", "post", "/api/v1/users", {"email": "n\x00@x.test", "display_name": "n", "role": "trainee", "password": "a long enough password 1"}, "email"),
    ("token name", "post", "/api/v1/tokens", {"name": "a\u009bb", "scopes": ["read"]}, "name"),
    ("study name NUL", "post", "/api/v1/robot/studies", {"name": "a\x00", "mode": "simulated", "objective": "feature", "target": "smoothness"}, "name"),
]  # fmt: skip


def _resolve(value, world):  # type: ignore[no-untyped-def]
    names = {
        "SUBJECT": world.subject.id,
        "TRIAL": world.trial.id,
        "EXPERT": world.expert.id,
        "TRIAL_URL": f"/api/v1/trials/{world.trial.id}",
        "EXPERT_URL": f"/api/v1/experts/{world.expert.id}",
    }
    if isinstance(value, dict):
        return {k: _resolve(v, world) for k, v in value.items()}
    return names.get(value, value) if isinstance(value, str) else value


@pytest.mark.parametrize(
    ("case", "method", "url", "body", "field"), BAD_TEXT, ids=[c[0] for c in BAD_TEXT]
)
def test_control_characters_are_refused_naming_the_field(
    case, method, url, body, field, as_admin, world, session
):
    if url == "INSTRUMENT_URL":
        instrument = as_admin.post("/api/v1/instruments", json={"serial": "I-9", "name": "ok"})
        url = f"/api/v1/instruments/{instrument.json()['id']}"
    before = snapshot(session)
    error = assert_error(
        getattr(as_admin, method)(_resolve(url, world), json=_resolve(body, world)), 422
    )
    assert field in error["message"] and "control character" in error["message"], error
    assert "out of range" not in error["message"]
    assert snapshot(session) == before


def test_multi_line_text_keeps_newlines_and_tabs(as_admin, world):
    response = as_admin.patch(
        f"/api/v1/trials/{world.trial.id}", json={"notes": "line 1\n\tline 2"}
    )
    assert response.status_code == 200, response.text
    assert response.json()["notes"] == "line 1\n\tline 2"


def test_a_nul_in_a_query_string_is_refused_as_a_control_character(as_admin):
    error = assert_error(as_admin.get("/api/v1/audit", params={"entity": "trial\x00"}), 422)
    assert "entity" in error["message"] and "control character" in error["message"], error


def test_a_nul_in_a_page_cursor_is_refused_as_not_a_cursor(as_admin):
    forged = base64.urlsafe_b64encode(json.dumps(["S\x00", 1]).encode()).decode().rstrip("=")
    error = assert_error(as_admin.get("/api/v1/subjects", params={"after": forged}), 422)
    assert "not a cursor" in error["message"], error


def _export(as_admin, world) -> dict:  # type: ignore[no-untyped-def, type-arg]
    document = as_admin.get(f"/api/v1/cohorts/{world.cohort.id}/export").json()
    for t in document["trials"]:
        t["label"] = "new-" + t["label"]
        t["attempt"] = 9
    return document


@pytest.mark.parametrize(
    ("where", "value", "field"),
    [
        (("trials", 0, "label"), "a\r\nSet-Cookie: x=1", "label"),
        (("trials", 0, "notes"), "a\x00b", "notes"),
        (("cohort", "name"), "new\x00", "cohort name"),
        (("experts", 0, "name"), "a\u0085", "name"),
    ],
    ids=["label", "notes", "cohort", "expert"],
)
def test_the_import_refuses_control_characters(where, value, field, as_admin, world, session):
    document = _export(as_admin, world)
    document["experts"] = [{"code": "X", "name": "Expert X", "scale_max": 3}]
    target = document
    for key in where[:-1]:
        target = target[key]
    target[where[-1]] = value
    before = snapshot(session)
    error = assert_error(as_admin.post("/api/v1/import", json=document), 422)
    assert field in error["message"] and "control character" in error["message"], error
    assert snapshot(session) == before


def test_the_import_refuses_a_code_with_a_trailing_newline(as_admin, world, session):
    document = _export(as_admin, world)
    document["subjects"][0]["code"] = "S01\n"
    for t in document["trials"]:
        t["subject"] = "S01\n"
    before = snapshot(session)
    error = assert_error(as_admin.post("/api/v1/import", json=document), 422)
    assert "subject code" in error["message"], error
    assert snapshot(session) == before


def test_a_nul_that_reaches_the_database_gets_an_honest_message(app, as_admin, database_url):
    """Validation refuses NULs first; should one still reach PostgreSQL, the answer says what."""
    if not database_url.startswith("postgresql"):
        pytest.skip("SQLite stores a NUL; only PostgreSQL refuses one")
    probe = APIRouter()

    @probe.post("/api/v1/test-nul-probe")
    def _probe(session: DbSession) -> None:
        session.execute(text("SELECT :value"), {"value": "a\x00b"})

    app.include_router(probe)
    error = assert_error(as_admin.post("/api/v1/test-nul-probe"), 422, "validation_error")
    assert "NUL" in error["message"] and "out of range" not in error["message"], error
