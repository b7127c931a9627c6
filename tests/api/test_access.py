"""Access: 401 without credentials, trainees see only their subject, revoked tokens stop at once."""

from __future__ import annotations

from forceskill.api.ratelimit import LoginBackoff


def test_unauthenticated_requests_get_401(client):
    for path in ("/api/v1/trials", "/api/v1/subjects", "/api/v1/cohorts", "/api/v1/auth/me"):
        response = client.get(path)
        assert response.status_code == 401
        assert response.json()["error"]["code"] == "not_authenticated"


def test_health_needs_no_login(client):
    response = client.get("/api/v1/health")
    assert response.status_code == 200
    assert response.json()["status"] == "ok"


def test_trainee_lists_only_own_trials(as_trainee, world):
    labels = [t["label"] for t in as_trainee.get("/api/v1/trials").json()["items"]]
    assert labels == [world.trial.label]


def test_trainee_cannot_read_another_subjects_trial(as_trainee, world):
    # 404, as for a row that does not exist (issue 10 finding 16)
    assert as_trainee.get(f"/api/v1/trials/{world.other_trial.id}").status_code == 404
    assert as_trainee.get(f"/api/v1/trials/{world.other_trial.id}/incisions").status_code == 404
    assert as_trainee.get(f"/api/v1/subjects/{world.other_subject.id}").status_code == 404
    filtered = as_trainee.get(f"/api/v1/trials?subject_id={world.other_subject.id}").json()
    assert filtered["items"] == []


def test_instructor_sees_only_their_cohorts(as_instructor, world):
    labels = {t["label"] for t in as_instructor.get("/api/v1/trials").json()["items"]}
    assert labels == {world.trial.label}


def test_admin_sees_everything(as_admin, world):
    labels = {t["label"] for t in as_admin.get("/api/v1/trials").json()["items"]}
    assert labels == {world.trial.label, world.other_trial.label}


def test_revoked_token_stops_working_at_once(as_trainee, client):
    created = as_trainee.post("/api/v1/tokens", json={"name": "bridge", "scopes": ["read"]})
    assert created.status_code == 201
    token = created.json()["token"]
    bearer = {"Authorization": f"Bearer {token}"}
    assert client.get("/api/v1/trials", headers=bearer).status_code == 200
    revoked = as_trainee.delete(f"/api/v1/tokens/{created.json()['id']}")
    assert revoked.status_code == 200
    assert client.get("/api/v1/trials", headers=bearer).status_code == 401


def test_token_scope_limits_writes(as_trainee, client, world):
    token = as_trainee.post("/api/v1/tokens", json={"name": "ro", "scopes": ["read"]}).json()
    bearer = {"Authorization": f"Bearer {token['token']}"}
    response = client.post("/api/v1/trials", json={"subject_id": world.subject.id}, headers=bearer)
    assert response.status_code == 403
    escalate = client.post(
        "/api/v1/tokens", json={"name": "rw", "scopes": ["write"]}, headers=bearer
    )
    assert escalate.status_code == 403


def test_trainee_cannot_hold_admin_scope(as_trainee):
    response = as_trainee.post("/api/v1/tokens", json={"name": "x", "scopes": ["admin"]})
    assert response.status_code == 403


def test_cookie_writes_need_csrf(as_trainee, world):
    del as_trainee.headers["X-CSRF-Token"]
    response = as_trainee.post("/api/v1/trials", json={"subject_id": world.subject.id})
    assert response.status_code == 403
    assert "CSRF" in response.json()["error"]["message"]


def test_session_cookie_is_httponly_and_samesite(client, world):
    response = client.post(
        "/api/v1/auth/login",
        json={"email": world.trainee.email, "password": "correct horse battery"},
    )
    cookie = response.headers["set-cookie"].lower()
    assert "httponly" in cookie
    assert "samesite=strict" in cookie


def test_failed_logins_are_rate_limited(app, client, world):
    app.state.login_limiter = LoginBackoff(5, clock=lambda: 0.0)  # time stands still
    body = {"email": world.trainee.email, "password": "wrong password"}
    codes = [client.post("/api/v1/auth/login", json=body).status_code for _ in range(6)]
    assert codes[:5] == [401] * 5
    assert codes[5] == 429
    right = {"email": world.trainee.email, "password": "correct horse battery"}
    assert client.post("/api/v1/auth/login", json=right).status_code == 429


def test_logout_ends_the_session(as_trainee):
    assert as_trainee.post("/api/v1/auth/logout").status_code == 204
    assert as_trainee.get("/api/v1/auth/me").status_code == 401


def test_only_admin_manages_users(as_instructor, as_admin):
    assert as_instructor.get("/api/v1/users").status_code == 403
    created = as_admin.post(
        "/api/v1/users",
        json={
            "email": "new@test.local",
            "display_name": "New",
            "role": "trainee",
            "password": "long enough password",
        },
    )
    assert created.status_code == 201
    assert created.json()["role"] == "trainee"
