"""Finding 7: a new password ends the user's other sessions and revokes their API tokens.

Decision: tokens are revoked too (whoever learnt the old password may have minted one); the
credential making the change, if it is the user's own, stays valid.
"""

from __future__ import annotations

from fastapi.testclient import TestClient
from tests.conftest import login_client

NEW_PASSWORD = "a brand new passphrase"


def _token(client) -> dict:  # type: ignore[no-untyped-def]
    created = client.post("/api/v1/tokens", json={"name": "bridge", "scopes": ["read"]})
    assert created.status_code == 201
    return created.json()


def _bearer(app, token: dict) -> TestClient:  # type: ignore[no-untyped-def]
    return TestClient(app, headers={"Authorization": f"Bearer {token['token']}"})


def test_finding_7_an_admin_reset_ends_every_session_and_token_of_the_user(
    app, as_admin, as_trainee, world
):
    token = _token(as_trainee)
    assert _bearer(app, token).get("/api/v1/auth/me").status_code == 200
    reset = as_admin.patch(f"/api/v1/users/{world.trainee.id}", json={"password": NEW_PASSWORD})
    assert reset.status_code == 200
    assert as_trainee.get("/api/v1/auth/me").status_code == 401  # the session ended
    assert _bearer(app, token).get("/api/v1/auth/me").status_code == 401  # the token revoked
    assert as_admin.get("/api/v1/auth/me").status_code == 200  # the admin's session stays
    audit = as_admin.get("/api/v1/audit", params={"entity": "user", "action": "update"})
    details = audit.json()["items"][0]["details"]
    assert details == {"password": True, "sessions_ended": 1, "tokens_revoked": 1}


def test_finding_7_changing_your_own_password_keeps_only_this_session(app, world):
    here = login_client(app, world.trainee.email)
    elsewhere = login_client(app, world.trainee.email)
    token = _token(here)
    wrong = here.post(
        "/api/v1/auth/password",
        json={"current_password": "not it at all", "new_password": NEW_PASSWORD},
    )
    assert wrong.status_code == 403
    assert elsewhere.get("/api/v1/auth/me").status_code == 200  # nothing changed
    changed = here.post(
        "/api/v1/auth/password",
        json={"current_password": "correct horse battery", "new_password": NEW_PASSWORD},
    )
    assert changed.status_code == 204
    assert here.get("/api/v1/auth/me").status_code == 200
    assert elsewhere.get("/api/v1/auth/me").status_code == 401
    assert _bearer(app, token).get("/api/v1/auth/me").status_code == 401
    relogin = TestClient(app).post(
        "/api/v1/auth/login", json={"email": world.trainee.email, "password": NEW_PASSWORD}
    )
    assert relogin.status_code == 200


def test_a_token_cannot_change_the_password(app, as_trainee):
    token = as_trainee.post("/api/v1/tokens", json={"name": "w", "scopes": ["write"]}).json()
    response = _bearer(app, token).post(
        "/api/v1/auth/password",
        json={"current_password": "correct horse battery", "new_password": NEW_PASSWORD},
    )
    assert response.status_code == 403
