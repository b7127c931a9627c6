# ruff: noqa: E501 - the case table reads best one case per line
"""Bad input gets the documented error body, a message a person can act on, and changes nothing."""

from __future__ import annotations

import pytest
from sqlalchemy import func, select

from forceskill.storage.base import Base


def snapshot(session) -> dict[str, int]:
    """Row count of every table except the audit-free login sessions."""
    session.expire_all()
    return {
        table.name: session.scalar(select(func.count()).select_from(table))
        for table in Base.metadata.sorted_tables
        if table.name != "login_session"
    }


def assert_error(response, status: int, code: str | None = None) -> dict:
    assert response.status_code == status, response.text
    body = response.json()
    assert set(body) == {"error"}
    assert set(body["error"]) == {"code", "message", "details"}
    assert body["error"]["message"]
    if code:
        assert body["error"]["code"] == code
    return body["error"]


@pytest.fixture
def upload_url(world) -> str:
    return f"/api/v1/trials/{world.trial.id}/incisions"


CASES = [
    ("malformed json", "put", "upload", {"content": b"{not json", "headers": {"Content-Type": "application/json"}}, 422),
    ("malformed csv header", "put", "upload", {"content": b"a,b\n1,2\n", "headers": {"Content-Type": "text/csv"}}, 422),
    ("csv wrong types", "put", "upload", {"content": b"incision,sample,force\n1,0,abc\n", "headers": {"Content-Type": "text/csv"}}, 422),
    ("csv missing samples", "put", "upload", {"content": b"incision,sample,force\n1,0,1\n1,2,1\n", "headers": {"Content-Type": "text/csv"}}, 422),
    ("nan in json", "put", "upload", {"content": b'{"profiles": [[1, NaN, 2]]}', "headers": {"Content-Type": "application/json"}}, 422),
    ("wrong types json", "put", "upload", {"json": {"profiles": "many"}}, 422),
    ("unknown field", "put", "upload", {"json": {"profiles": [[1, 2]], "colour": "red"}}, 422),
    ("oversized upload", "put", "upload", {"content": b"incision,sample,force\n" + b"1,0,1.0\n" * 300_000, "headers": {"Content-Type": "text/csv"}}, 413),
    ("unknown trial", "put", "/api/v1/trials/999999/incisions", {"json": {"profiles": [[1, 2]]}}, 404),
    ("unknown subject", "post", "/api/v1/trials", {"json": {"subject_id": 999999}}, 404),
    ("duplicate subject code", "post", "/api/v1/subjects", {"json": {"code": "S01", "cohort_id": "COHORT"}}, 409),
    ("bad subject code", "post", "/api/v1/subjects", {"json": {"code": "has space", "cohort_id": "COHORT"}}, 422),
    ("out of range score", "post", "/api/v1/ratings", {"json": {"expert_id": "EXPERT", "trial_id": "TRIAL", "score": 7}}, 422),
    ("duplicate expert", "post", "/api/v1/experts", {"json": {"code": "X", "name": "again"}}, 409),
    ("wrong type attempt", "post", "/api/v1/trials", {"json": {"subject_id": "SUBJECT", "attempt": "first"}}, 422),
    ("duplicate attempt", "post", "/api/v1/trials", {"json": {"subject_id": "SUBJECT", "attempt": 1}}, 409),
    ("null subject code", "patch", "SUBJECT_URL", {"json": {"code": None}}, 422),
]  # fmt: skip


def _resolve(value, world, upload_url):  # type: ignore[no-untyped-def]
    names = {
        "COHORT": world.cohort.id,
        "EXPERT": world.expert.id,
        "TRIAL": world.trial.id,
        "SUBJECT": world.subject.id,
        "upload": upload_url,
        "SUBJECT_URL": f"/api/v1/subjects/{world.subject.id}",
    }
    if isinstance(value, dict):
        return {k: _resolve(v, world, upload_url) for k, v in value.items()}
    if isinstance(value, str):
        return names.get(value, value)
    return value


@pytest.mark.parametrize(
    ("name", "method", "url", "kwargs", "status"), CASES, ids=[c[0] for c in CASES]
)
def test_bad_input_changes_nothing(
    name, method, url, kwargs, status, as_admin, world, session, upload_url
):
    before = snapshot(session)
    incisions_before = [i.force_normalised for i in world.trial.incisions]
    url = _resolve(url, world, upload_url)
    response = getattr(as_admin, method)(url, **_resolve(kwargs, world, upload_url))
    assert_error(response, status)
    assert snapshot(session) == before
    session.refresh(world.trial)
    assert [i.force_normalised for i in world.trial.incisions] == incisions_before


def test_validation_error_names_the_field(as_admin):
    error = assert_error(as_admin.post("/api/v1/trials", json={"subject_id": "x"}), 422)
    assert "subject_id" in error["message"]


def test_unknown_route_uses_error_body(as_admin):
    assert_error(as_admin.get("/api/v1/nowhere"), 404, "not_found")


def test_ids_beyond_64_bits_are_refused_not_a_crash(as_admin):
    assert_error(as_admin.get(f"/api/v1/trials/{2**70}"), 422, "validation_error")
