"""Issue 27 item 6: errors at the edge. Malformed JSON bodies (not UTF-8, nested too deep) get
a 422 with the error body on every JSON route and change nothing; a crash outside the crash
guard, answered by Starlette's outermost handler, still carries the security headers."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient
from starlette.types import ASGIApp, Receive, Scope, Send
from tests.api.test_bad_input import assert_error, snapshot

from forceskill.api.app import create_app
from forceskill.api.json_body import MAX_DEPTH
from forceskill.api.security_headers import COMMON_HEADERS, OTHER_POLICY
from forceskill.settings import Settings

ROUTES = ["/api/v1/cohorts", "/api/v1/import"]


def nested(depth: int) -> bytes:
    """A cohort whose description is ``depth`` - 1 lists deep (the object is one level)."""
    return b'{"name": "deep", "description": ' + b"[" * (depth - 1) + b"]" * (depth - 1) + b"}"


MALFORMED = [
    ("latin-1", '{"name": "Zürich"}'.encode("latin-1"), "not UTF-8 text (byte 11)"),
    ("UTF-16", '{"name": "demo"}'.encode("utf-16"), "not UTF-8 text (byte 0)"),
    ("UTF-32", '{"name": "demo"}'.encode("utf-32"), "not UTF-8 text"),
    ("one level too deep", nested(MAX_DEPTH + 1), f"nested more than {MAX_DEPTH} levels"),
    ("100,000 levels", b"[" * 100_000 + b"]" * 100_000, f"nested more than {MAX_DEPTH} levels"),
    ("brackets in strings do not count", b'{"a": "' + b"[" * 100 + b'", "b": ' + b"[" * 65
     + b"]" * 65 + b"}", "nested more than"),
]  # fmt: skip


@pytest.mark.parametrize("route", ROUTES)
@pytest.mark.parametrize(("name", "body", "fragment"), MALFORMED, ids=[m[0] for m in MALFORMED])
def test_a_malformed_json_body_is_422_and_changes_nothing(
    as_admin, session, route, name, body, fragment
):
    before = snapshot(session)
    for media in ("application/json", "application/merge-patch+json", None):
        headers = {"Content-Type": media} if media else {}
        error = assert_error(as_admin.post(route, content=body, headers=headers), 422)
        assert error["code"] == "validation_error" and fragment in error["message"], error
    assert snapshot(session) == before


def test_json_at_the_depth_limit_and_in_strings_is_parsed(as_admin, session):
    deep = as_admin.post("/api/v1/cohorts", content=nested(MAX_DEPTH),
                         headers={"Content-Type": "application/json"})  # fmt: skip
    error = assert_error(deep, 422, "validation_error")
    assert "description" in error["message"]  # refused by the schema, not the guard
    quoted = json.dumps({"name": "[{" * 200 + "é", "description": '\\"]]'})
    made = as_admin.post("/api/v1/cohorts", content=quoted.encode(),
                         headers={"Content-Type": "application/json"})  # fmt: skip
    assert made.status_code == 422 or made.status_code == 201, made.text
    assert "nested" not in made.text


class FailingOutside:
    """A middleware that fails outside the crash guard (as a bug in an outer layer would)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["path"] == "/api/v1/health":
            raise RuntimeError("a bug outside the crash guard")
        await self.app(scope, receive, send)


def test_a_crash_outside_every_middleware_has_the_error_body_and_headers(migrated_databases):
    app = create_app(
        Settings(database_url=migrated_databases.url("sqlite"), secret_key="edge-" + "k" * 40)
    )
    app.add_middleware(FailingOutside)  # outermost: outside the security headers too
    with TestClient(app, raise_server_exceptions=False) as client:
        crashed = client.get("/api/v1/health")
    assert crashed.status_code == 500
    assert crashed.json() == {
        "error": {
            "code": "internal_error",
            "message": "the server failed; this is logged",
            "details": None,
        }
    }
    for name, value in COMMON_HEADERS.items():
        assert crashed.headers[name] == value
    assert crashed.headers["content-security-policy"] == OTHER_POLICY
