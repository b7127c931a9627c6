"""Admin routes the admin page uses: users, tokens, the audit log; non-admins get 403."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from tests.conftest import login_client

NEW_USER = {
    "email": "new.trainee@test.local",
    "display_name": "New trainee",
    "role": "trainee",
    "password": "long enough password",
}


def test_admin_creates_promotes_resets_and_deactivates_a_user(app, as_admin):
    created = as_admin.post("/api/v1/users", json=NEW_USER)
    assert created.status_code == 201, created.text
    user = created.json()
    promoted = as_admin.patch(f"/api/v1/users/{user['id']}", json={"role": "instructor"})
    assert promoted.json()["role"] == "instructor"
    reset = as_admin.patch(f"/api/v1/users/{user['id']}", json={"password": "a brand new one"})
    assert reset.status_code == 200
    login = TestClient(app).post(
        "/api/v1/auth/login", json={"email": NEW_USER["email"], "password": "a brand new one"}
    )
    assert login.status_code == 200
    off = as_admin.patch(f"/api/v1/users/{user['id']}", json={"is_active": False})
    assert off.json()["is_active"] is False
    refused = TestClient(app).post(
        "/api/v1/auth/login", json={"email": NEW_USER["email"], "password": "a brand new one"}
    )
    assert refused.status_code == 401
    log = as_admin.get("/api/v1/audit", params={"entity": "user"}).json()
    mine = [e for e in log["items"] if e["entity_id"] == user["id"]]
    assert [(e["action"], e["user_email"]) for e in mine] == [
        ("update", "admin@test.local"),
        ("login", NEW_USER["email"]),
        ("update", "admin@test.local"),
        ("update", "admin@test.local"),
        ("create", "admin@test.local"),
    ]


@pytest.mark.parametrize(
    ("body", "status", "message"),
    [
        ({**NEW_USER, "email": "admin@test.local"}, 409, "already exists"),
        ({**NEW_USER, "password": "short"}, 422, "password"),
        ({**NEW_USER, "role": "superuser"}, 422, "role"),
        ({**NEW_USER, "email": "no-at-sign"}, 422, "email"),
    ],
)
def test_bad_user_gets_error_body_and_changes_nothing(as_admin, body, status, message):
    before = len(as_admin.get("/api/v1/users").json())
    response = as_admin.post("/api/v1/users", json=body)
    assert response.status_code == status
    assert message in response.json()["error"]["message"]
    assert len(as_admin.get("/api/v1/users").json()) == before


def test_token_created_shown_once_listed_and_revoked(app, as_admin):
    created = as_admin.post("/api/v1/tokens", json={"name": "bridge", "scopes": ["read"]})
    assert created.status_code == 201, created.text
    token = created.json()
    assert token["token"].startswith(token["prefix"])
    bearer = TestClient(app, headers={"Authorization": f"Bearer {token['token']}"})
    assert bearer.get("/api/v1/instruments").status_code == 200
    listed = as_admin.get("/api/v1/tokens").json()
    assert [t["name"] for t in listed] == ["bridge"]
    assert "token" not in listed[0]
    revoked = as_admin.delete(f"/api/v1/tokens/{token['id']}")
    assert revoked.json()["revoked_at"] is not None
    assert bearer.get("/api/v1/instruments").status_code == 401


def test_bad_token_scope_gets_error_body(as_admin):
    response = as_admin.post("/api/v1/tokens", json={"name": "x", "scopes": ["root"]})
    assert response.status_code == 422
    assert "unknown scopes" in response.json()["error"]["message"]
    assert as_admin.get("/api/v1/tokens").json() == []


def test_audit_log_is_paginated_newest_first(as_admin):
    for k in range(3):
        as_admin.post("/api/v1/tokens", json={"name": f"t{k}", "scopes": ["read"]})
    first = as_admin.get("/api/v1/audit", params={"page_size": 2}).json()
    second = as_admin.get("/api/v1/audit", params={"page_size": 2, "page": 2}).json()
    assert first["total"] == second["total"] >= 4
    ids = [e["id"] for e in first["items"] + second["items"]]
    assert ids == sorted(ids, reverse=True)
    tokens = as_admin.get("/api/v1/audit", params={"entity": "api_token"}).json()
    assert [e["details"]["scopes"] for e in tokens["items"]] == [["read"]] * 3


ADMIN_ROUTES = [
    ("get", "/api/v1/users", None),
    ("post", "/api/v1/users", NEW_USER),
    ("patch", "/api/v1/users/1", {"role": "admin"}),
    ("get", "/api/v1/audit", None),
]


@pytest.mark.parametrize("who", ["instructor", "trainee"])
def test_non_admin_gets_403_on_admin_routes(app, world, who):
    client = login_client(app, getattr(world, who).email)
    for method, path, body in ADMIN_ROUTES:
        kwargs = {"json": body} if body is not None else {}
        response = getattr(client, method)(path, **kwargs)
        assert response.status_code == 403, (method, path)
        assert response.json()["error"]["code"] == "forbidden"
    assert client.get("/api/v1/auth/status").json()["user"]["role"] == who


def test_read_only_admin_token_cannot_read_the_audit_log(app, as_admin):
    token = as_admin.post("/api/v1/tokens", json={"name": "ro", "scopes": ["read"]}).json()
    bearer = TestClient(app, headers={"Authorization": f"Bearer {token['token']}"})
    response = bearer.get("/api/v1/audit")
    assert response.status_code == 403
    assert "'admin' scope" in response.json()["error"]["message"]
