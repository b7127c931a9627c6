"""Issue 21 row 10: production mode sends the session cookie only over HTTPS unless told not to,
and says so in the log when told not to."""

from __future__ import annotations

import logging

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from forceskill.api.app import create_app
from forceskill.settings import Settings
from tests import factories

KEY = "settings-test-" + "k" * 40


@pytest.fixture(autouse=True)
def _no_cookie_setting_in_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("FORCESKILL_COOKIE_SECURE", raising=False)
    monkeypatch.delenv("FORCESKILL_MODE", raising=False)


def test_production_cookies_are_secure_by_default() -> None:
    assert Settings(mode="production", secret_key=KEY).cookie_secure is True
    assert Settings(mode="local").cookie_secure is False


def test_production_with_insecure_cookies_set_from_the_environment_warns(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setenv("FORCESKILL_MODE", "production")
    monkeypatch.setenv("FORCESKILL_COOKIE_SECURE", "false")
    with caplog.at_level(logging.WARNING, logger="forceskill.settings"):
        settings = Settings(secret_key=KEY)
    assert settings.cookie_secure is False
    assert any("FORCESKILL_COOKIE_SECURE" in r.getMessage() for r in caplog.records)


def test_local_mode_does_not_warn(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setenv("FORCESKILL_COOKIE_SECURE", "false")
    with caplog.at_level(logging.WARNING, logger="forceskill.settings"):
        Settings(secret_key=KEY)
    assert caplog.records == []


def test_a_production_login_sets_a_secure_cookie(database_url, session_factory, world) -> None:  # type: ignore[no-untyped-def]
    app = create_app(Settings(mode="production", database_url=database_url, secret_key=KEY))
    app.state.engine.dispose()
    app.state.session_factory = session_factory
    with TestClient(app, base_url="https://testserver") as client:
        response = client.post(
            "/api/v1/auth/login",
            json={"email": world.trainee.email, "password": factories.PASSWORD},
        )
    assert response.status_code == 200, response.text
    cookie = response.headers["set-cookie"]
    assert "Secure" in cookie.split("; ")


@pytest.mark.parametrize(
    ("variable", "value"),
    [
        ("FORCESKILL_SAMPLE_RATE_HZ", "1e-300"),
        ("FORCESKILL_SAMPLE_RATE_HZ", "inf"),
        ("FORCESKILL_SAMPLE_RATE_HZ", "nan"),
        ("FORCESKILL_SAMPLE_RATE_HZ", "100001"),
        ("FORCESKILL_REFERENCE_FORCE_N", "1e-9"),
        ("FORCESKILL_REFERENCE_FORCE_N", "inf"),
    ],
)
def test_the_default_rate_and_reference_force_are_in_the_range_every_trial_has(
    monkeypatch: pytest.MonkeyPatch, variable: str, value: str
) -> None:
    """Issue 21 row 1: the site's defaults obey the range a trial's own values must (1-100,000
    Hz, 0.01-1,000 N), so a server never starts with a default every new trial would refuse."""
    monkeypatch.setenv(variable, value)
    with pytest.raises(ValidationError):
        Settings()


def test_xapi_is_off_unless_an_http_endpoint_is_set() -> None:
    from forceskill.services.xapi.config import from_settings

    assert from_settings(Settings(xapi_endpoint="  ")) is None
    config = from_settings(Settings(xapi_endpoint="https://lrs.example.org/xAPI", port=8123))
    assert config is not None and config.endpoint == "https://lrs.example.org/xAPI/"
    assert config.site_url == "http://127.0.0.1:8123/"
    for bad in ("ftp://lrs.example.org/xAPI/", "lrs.example.org", "javascript:alert(1)"):
        with pytest.raises(ValidationError, match="http"):
            Settings(xapi_endpoint=bad)
