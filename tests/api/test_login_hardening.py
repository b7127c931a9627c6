"""Finding 10: login back-off per account and address (no lock-out), bounded limiter memory,
proxy headers trusted only from FORCESKILL_TRUSTED_PROXIES, a dummy hash for unknown emails,
the NIST SP 800-63B password policy, and the last active admin kept."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from forceskill import cli
from forceskill.api.ratelimit import LoginBackoff
from forceskill.services.accounts import users
from forceskill.services.accounts.security import new_password, password_problem
from forceskill.settings import Settings

RIGHT = "correct horse battery"


class FrozenClock:
    """A clock the test moves by hand, so no assertion depends on elapsed time."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def _login(app, email: str, password: str, address: str = "10.0.0.1") -> object:  # type: ignore[no-untyped-def]
    client = TestClient(app, client=(address, 40000))
    return client.post("/api/v1/auth/login", json={"email": email, "password": password})


def test_finding_10_failures_back_off_per_account_and_address_never_lock_out(app, world):
    clock = FrozenClock()
    app.state.login_limiter = LoginBackoff(3, clock=clock)
    email = world.trainee.email
    assert [_login(app, email, "wrong!").status_code for _ in range(3)] == [401] * 3
    refused = _login(app, email, RIGHT)
    assert refused.status_code == 429
    assert refused.json()["error"]["details"] == {"retry_after_s": 1}
    # The real user elsewhere is not locked out by someone failing from 10.0.0.1.
    assert _login(app, email, RIGHT, address="10.0.0.2").status_code == 200
    clock.now += 1.0
    assert _login(app, email, "wrong!").status_code == 401  # 4th failure: wait doubles
    assert _login(app, email, RIGHT).json()["error"]["details"] == {"retry_after_s": 2}
    clock.now += 2.0
    assert _login(app, email, RIGHT).status_code == 200  # waiting is enough; success clears
    assert _login(app, email, "wrong!").status_code == 401


def test_finding_10_the_limiter_memory_is_bounded_and_forgets():
    clock = FrozenClock()
    limiter = LoginBackoff(3, max_keys=100, forget_after_s=3600, clock=clock)
    for k in range(5000):
        limiter.fail(f"user{k}@x|10.0.{k // 256}.{k % 256}")
    assert len(limiter) == 100
    clock.now += 3601
    assert limiter.wait_s("anything") == 0
    assert len(limiter) == 0


def test_finding_10_unknown_and_inactive_emails_spend_a_dummy_argon2_verification(
    app, world, session, monkeypatch
):
    checked: list[str] = []
    monkeypatch.setattr(users, "verify_against_dummy", checked.append)
    assert _login(app, "nobody@test.local", "some password").status_code == 401
    world.other_trainee.is_active = False
    session.commit()
    assert _login(app, world.other_trainee.email, RIGHT).status_code == 401
    assert checked == ["some password", RIGHT]
    assert _login(app, world.trainee.email, "wrong!").status_code == 401
    assert len(checked) == 2  # a known account verifies its own hash instead


@pytest.mark.parametrize(
    ("trusted", "proxy_headers", "allowed"),
    [("", False, []), ("10.0.0.5, 10.0.0.6", True, ["10.0.0.5", "10.0.0.6"])],
)
def test_finding_10_uvicorn_trusts_proxy_headers_only_from_trusted_proxies(
    monkeypatch, tmp_path, trusted, proxy_headers, allowed
):
    import uvicorn

    seen: dict[str, object] = {}
    monkeypatch.setattr(uvicorn, "run", lambda app, **kwargs: seen.update(kwargs))
    monkeypatch.setattr("forceskill.api.app.create_app", lambda settings: object())
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'x.db'}", trusted_proxies=trusted)
    cli._serve(settings)
    assert seen["proxy_headers"] is proxy_headers
    assert seen["forwarded_allow_ips"] == allowed


@pytest.mark.parametrize(
    ("password", "refused"),
    [
        ("short pass", True),  # under 12 characters
        ("password1234", True),  # among the most common
        ("aaaaaaaaaaaaaaaa", True),  # one or two characters repeated
        ("newuser@test.local", True),  # the account's own email
        ("forceskill1234", True),  # the service's name
        ("violet kettle drums", False),
    ],
)
def test_finding_10_password_policy(as_admin, password, refused):
    body = {"email": "newuser@test.local", "display_name": "New", "role": "trainee"}
    response = as_admin.post("/api/v1/users", json={**body, "password": password})
    assert (response.status_code == 422) is refused, response.text
    assert response.status_code == (422 if refused else 201)


def test_generated_passwords_pass_the_policy():
    assert all(password_problem(new_password()) is None for _ in range(200))


def test_finding_10_the_last_active_admin_cannot_demote_or_deactivate_themselves(as_admin, world):
    me = f"/api/v1/users/{world.admin.id}"
    assert as_admin.patch(me, json={"role": "instructor"}).status_code == 409
    assert as_admin.patch(me, json={"is_active": False}).status_code == 409
    second = as_admin.post(
        "/api/v1/users",
        json={
            "email": "second@test.local",
            "display_name": "Second",
            "role": "admin",
            "password": "violet kettle drums",
        },
    )
    assert second.status_code == 201
    assert as_admin.patch(me, json={"role": "instructor"}).status_code == 200
