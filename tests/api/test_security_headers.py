"""Finding 2 (issue 10): every page gets a strict Content-Security-Policy and security headers."""

from __future__ import annotations

import base64
import hashlib
import http.client
import json
import logging
import re

import pytest
from tests.scaleout.uvicorn_thread import serve

from forceskill.api.app import create_app
from forceskill.api.security_headers import COMMON_HEADERS, OTHER_POLICY
from forceskill.api.static import PAGES
from forceskill.settings import Settings

PAGE_ROUTES = [f"/{page}" for page in PAGES]


def directives(policy: str) -> dict[str, list[str]]:
    parsed: dict[str, list[str]] = {}
    for part in policy.split(";"):
        name, *values = part.split()
        parsed[name] = values
    return parsed


def assert_common_headers(response) -> None:  # type: ignore[no-untyped-def]
    assert response.headers["x-content-type-options"] == "nosniff"
    assert response.headers["referrer-policy"] == "same-origin"
    assert response.headers["x-frame-options"] == "DENY"


@pytest.mark.parametrize("path", PAGE_ROUTES)
def test_finding_2_every_page_has_a_strict_csp(client, path: str) -> None:
    response = client.get(path)
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/html")
    assert_common_headers(response)
    policy = directives(response.headers["content-security-policy"])
    assert policy["default-src"] == ["'self'"]
    assert policy["script-src"] == ["'self'"]
    assert policy["object-src"] == ["'none'"]
    assert policy["base-uri"] == ["'none'"]
    assert policy["frame-ancestors"] == ["'none'"]
    assert policy["connect-src"] == ["'self'"]  # CSP 3: 'self' includes same-origin ws/wss


@pytest.mark.parametrize("path", PAGE_ROUTES)
def test_finding_2_pages_have_no_inline_script_or_handler(client, path: str) -> None:
    """What the CSP would block must not be in the markup: every script is a file."""
    html = client.get(path).text
    assert re.findall(r"<script(?![^>]*\bsrc=)[^>]*>", html) == []
    assert re.findall(r"\son[a-z]+\s*=", html) == []
    assert "javascript:" not in html


@pytest.mark.parametrize("path", PAGE_ROUTES)
def test_finding_2_pages_share_one_head(client, path: str) -> None:
    html = client.get(path).text
    assert html.count('<link rel="stylesheet" href="/static/css/app.css">') == 1
    assert html.count("<title>") == 1 and " · forceskill</title>" in html


@pytest.mark.parametrize(
    "path",
    ["/api/v1/health", "/api/v1/auth/status", "/openapi.json", "/static/js/dom.js", "/trials?x=1"],
)
def test_finding_2_other_responses_get_security_headers(client, path: str) -> None:
    response = client.get(path)
    assert response.status_code == 200
    assert_common_headers(response)
    policy = directives(response.headers["content-security-policy"])
    assert "'unsafe-inline'" not in policy.get("script-src", [])
    assert policy["frame-ancestors"] == ["'none'"]


def test_finding_2_api_errors_get_the_deny_all_policy(client) -> None:
    response = client.get("/api/v1/users")
    assert response.status_code == 401
    assert_common_headers(response)
    assert directives(response.headers["content-security-policy"])["default-src"] == ["'none'"]


def test_finding_2_docs_allow_only_their_own_inline_script(client) -> None:
    response = client.get("/docs")
    assert response.status_code == 200
    policy = directives(response.headers["content-security-policy"])
    assert "'unsafe-inline'" not in policy["script-src"]
    inline = re.findall(r"<script>(.*?)</script>", response.text, re.DOTALL)
    assert inline, "FastAPI's Swagger page has an inline script"
    for block in inline:
        digest = base64.b64encode(hashlib.sha256(block.encode()).digest()).decode()
        assert f"'sha256-{digest}'" in policy["script-src"]
    assert policy["object-src"] == ["'none'"] and policy["frame-ancestors"] == ["'none'"]


def test_issue_21_row_5_a_crash_has_the_headers_and_keeps_the_connection(
    migrated_databases, caplog
) -> None:  # type: ignore[no-untyped-def]
    """A route that raises gets the error body and every security header, the traceback is
    logged, and the next request on the same keep-alive connection is answered."""
    app = create_app(
        Settings(database_url=migrated_databases.url("sqlite"), secret_key="crash-" + "k" * 40)
    )

    def crash() -> None:
        raise RuntimeError("a bug in a route")

    app.add_api_route("/api/v1/test-crash", crash, methods=["GET"])
    with serve(app) as base_url, caplog.at_level(logging.ERROR):
        connection = http.client.HTTPConnection(base_url.removeprefix("http://"), timeout=30)
        connection.request("GET", "/api/v1/test-crash")
        crashed = connection.getresponse()
        body = json.loads(crashed.read())
        assert crashed.status == 500
        assert body == {
            "error": {
                "code": "internal_error",
                "message": "the server failed; this is logged",
                "details": None,
            }
        }
        for name, value in COMMON_HEADERS.items():
            assert crashed.getheader(name) == value
        assert crashed.getheader("content-security-policy") == OTHER_POLICY
        connection.request("GET", "/api/v1/health")
        after = connection.getresponse()
        after.read()
        connection.close()
    assert after.status == 200
    logged = [r for r in caplog.records if r.exc_info and r.exc_info[0] is RuntimeError]
    assert logged, "the crash's traceback is logged"
