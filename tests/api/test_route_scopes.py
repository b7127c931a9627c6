"""Finding 6: every HTTP operation declares its scope, and a token without it is refused.

Table-driven from the app itself (`app.openapi()` and `app.routes`), so a route added without a
scope declaration fails here.
"""

from __future__ import annotations

import re

import pytest

from forceskill.api.app import api_routes
from forceskill.api.deps import ANY_SCOPE, PUBLIC, declared_scope
from forceskill.services.accounts.access import SCOPES, InsufficientScope

ABSENT_ID = "999999"
"""Every path parameter: an id no row has, so no operation below changes anything that exists."""


def _operations(app) -> list[tuple[str, str, str | None]]:  # type: ignore[no-untyped-def]
    """(method, path, x-required-scope) of every operation in the OpenAPI document."""
    return [
        (method.upper(), path, operation.get("x-required-scope"))
        for path, item in app.openapi()["paths"].items()
        for method, operation in item.items()
    ]


def _url(path: str) -> str:
    return re.sub(r"\{[^}]+\}", ABSENT_ID, path)


def _refused_for_scope(response) -> bool:  # type: ignore[no-untyped-def]
    if response.request.method == "HEAD":  # a HEAD answer has no body to name the scope
        return response.status_code == 403
    message = response.json()["error"]["message"] if response.status_code == 403 else ""
    return message.startswith(InsufficientScope.message_start)


@pytest.fixture
def tokens(as_admin) -> dict[str, str]:  # type: ignore[no-untyped-def]
    """An admin's token per scope, each holding only that scope."""
    made = {}
    for scope in SCOPES:
        response = as_admin.post(
            "/api/v1/tokens", json={"name": f"only-{scope}", "scopes": [scope]}
        )
        assert response.status_code == 201, response.text
        made[scope] = response.json()["token"]
    return made


def test_finding_6_every_api_route_declares_a_scope(app):
    routes = [r for r in api_routes(app.routes) if r.include_in_schema]
    assert len(routes) > 50
    undeclared = [f"{sorted(r.methods)} {r.path}" for r in routes if declared_scope(r) is None]
    assert undeclared == []
    operations = _operations(app)
    assert len(operations) == sum(len(r.methods) for r in routes)
    assert [(m, p) for m, p, scope in operations if scope is None] == []
    allowed = {*SCOPES, PUBLIC, ANY_SCOPE}
    assert {scope for _, _, scope in operations} <= allowed


def test_finding_6_every_operation_refuses_every_other_scope(app, client, tokens):
    checked = 0
    for method, path, declared in _operations(app):
        for scope, token in tokens.items():
            body = {} if method in {"POST", "PUT", "PATCH"} else None
            response = client.request(
                method, _url(path), json=body, headers={"Authorization": f"Bearer {token}"}
            )
            assert response.status_code != 500, (method, path, scope, response.text)
            refused = _refused_for_scope(response)
            if declared in (scope, PUBLIC, ANY_SCOPE):
                assert not refused, (method, path, scope)
            else:
                assert refused, (method, path, scope, response.status_code, response.text)
                checked += 1
    assert checked > 200


def test_finding_6_an_ingest_only_admin_token_cannot_administer(
    client, tokens, as_trainee, as_admin
):
    theirs = as_trainee.post("/api/v1/tokens", json={"name": "bridge", "scopes": ["ingest"]})
    assert theirs.status_code == 201
    their_id = theirs.json()["id"]
    ingest = {"Authorization": f"Bearer {tokens['ingest']}"}
    assert client.get("/api/v1/tokens", headers=ingest).status_code == 403
    assert client.get("/api/v1/users", headers=ingest).status_code == 403
    assert client.delete(f"/api/v1/tokens/{their_id}", headers=ingest).status_code == 403
    # Without the admin scope, an admin's token sees and revokes only that admin's tokens.
    read = {"Authorization": f"Bearer {tokens['read']}"}
    assert their_id not in {t["id"] for t in client.get("/api/v1/tokens", headers=read).json()}
    write = {"Authorization": f"Bearer {tokens['write']}"}
    assert client.delete(f"/api/v1/tokens/{their_id}", headers=write).status_code == 404
    everyone = as_admin.get("/api/v1/tokens").json()
    assert next(t for t in everyone if t["id"] == their_id)["revoked_at"] is None


def test_finding_6_patching_an_expert_needs_write(client, tokens, world):
    read = {"Authorization": f"Bearer {tokens['read']}"}
    response = client.patch(
        f"/api/v1/experts/{world.expert.id}", json={"name": "renamed"}, headers=read
    )
    assert response.status_code == 403
    write = {"Authorization": f"Bearer {tokens['write']}"}
    response = client.patch(
        f"/api/v1/experts/{world.expert.id}", json={"name": "renamed"}, headers=write
    )
    assert response.status_code == 200


RATING_ROUTES = {
    ("GET", "/api/v1/expert-links"): "admin",
    ("PUT", "/api/v1/experts/{expert_id}/link"): "admin",
    ("DELETE", "/api/v1/experts/{expert_id}/link"): "admin",
    ("GET", "/api/v1/trials/{trial_id}/my-rating"): "read",
    ("PUT", "/api/v1/trials/{trial_id}/my-rating"): "write",
}
"""Issue 12 item 6: linking an account to an expert is an admin's; rating needs write."""


def test_rating_routes_declare_their_scopes(app):
    declared = {(m, p): scope for m, p, scope in _operations(app)}
    assert {key: declared.get(key) for key in RATING_ROUTES} == RATING_ROUTES


def test_job_routes_declare_read_and_refuse_a_token_without_it(app, client, tokens):
    declared = {(m, p): s for m, p, s in _operations(app) if p.startswith("/api/v1/jobs")}
    assert declared == {
        ("GET", "/api/v1/jobs/{job_id}"): "read",
        ("GET", "/api/v1/jobs/{job_id}/result"): "read",
    }
    ingest = {"Authorization": f"Bearer {tokens['ingest']}"}
    assert _refused_for_scope(client.get(f"/api/v1/jobs/{ABSENT_ID}", headers=ingest))
    read = {"Authorization": f"Bearer {tokens['read']}"}
    assert client.get(f"/api/v1/jobs/{ABSENT_ID}", headers=read).status_code == 404


REFERENCE_ROUTES = {
    ("GET", "/api/v1/references"): "admin",
    ("POST", "/api/v1/references/builds"): "admin",
    ("GET", "/api/v1/references/reanalyses"): "admin",
    ("POST", "/api/v1/references/reanalyses"): "admin",
    ("GET", "/api/v1/references/reanalyses/{batch_id}"): "admin",
    ("GET", "/api/v1/references/{reference_id}"): "admin",
    ("POST", "/api/v1/references/{reference_id}/activate"): "admin",
    ("POST", "/api/v1/references/{reference_id}/evidence"): "admin",
}
"""Issue 12 item 7: building, activating and re-analysing reference versions is an admin's
(issue 23: and asking for a version's evidence)."""


def test_reference_routes_are_all_admin_and_refuse_a_read_token(app, client, tokens):
    declared = {(m, p): s for m, p, s in _operations(app) if p.startswith("/api/v1/references")}
    assert declared == REFERENCE_ROUTES
    read = {"Authorization": f"Bearer {tokens['read']}"}
    assert _refused_for_scope(client.get("/api/v1/references", headers=read))
    admin = {"Authorization": f"Bearer {tokens['admin']}"}
    assert client.get(f"/api/v1/references/{ABSENT_ID}", headers=admin).status_code == 404
