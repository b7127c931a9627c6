"""Finding 18: every API timestamp is UTC with an offset, on SQLite and on PostgreSQL."""

from __future__ import annotations

from datetime import datetime, timedelta


def _assert_utc(value: str) -> None:
    moment = datetime.fromisoformat(value)
    assert moment.utcoffset() == timedelta(0), value


def test_finding_18_response_timestamps_carry_a_utc_offset(as_admin, world):
    token = as_admin.post("/api/v1/tokens", json={"name": "t", "scopes": ["read"]}).json()
    _assert_utc(token["created_at"])
    [listed] = as_admin.get("/api/v1/tokens").json()
    _assert_utc(listed["created_at"])
    _assert_utc(listed["last_used_at"] or listed["created_at"])
    revoked = as_admin.delete(f"/api/v1/tokens/{token['id']}").json()
    _assert_utc(revoked["revoked_at"])
    users = as_admin.get("/api/v1/users").json()
    assert users
    for user in users:
        _assert_utc(user["created_at"])
    entries = as_admin.get("/api/v1/audit").json()["items"]
    assert entries
    for entry in entries:
        _assert_utc(entry["at"])


def test_finding_18_stored_times_read_back_aware(session, world):
    session.expire_all()
    assert world.admin.created_at.utcoffset() == timedelta(0)
