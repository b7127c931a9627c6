"""Issue 21 row 10: the error answers are part of the contract. A wrong method's 405 names the
path's methods in `Allow`, and every operation declares the error responses it can give, with
the one error body."""

from __future__ import annotations

import re

import pytest

HTTP_METHODS = ("get", "put", "post", "delete", "patch", "head", "options")  # tus: HEAD, OPTIONS


def _concrete(path: str) -> str:
    return re.sub(r"\{[^/}]+\}", "1", path)


def _allowed(response) -> set[str]:  # type: ignore[no-untyped-def]
    return {m.strip() for m in response.headers.get("allow", "").split(",") if m.strip()}


def test_every_wrong_method_answers_405_with_the_paths_methods_in_allow(client) -> None:  # type: ignore[no-untyped-def]
    """Also where the path would fit another path's parameter (GET /references/builds is not
    GET /references/{reference_id} with a bad id: it is a wrong method on /references/builds)."""
    paths = client.app.openapi()["paths"]
    wrong = {}
    for path, operations in paths.items():
        declared = {m.upper() for m in operations if m in HTTP_METHODS}
        for method in ("GET", "PUT", "DELETE", "PATCH", "POST", "OPTIONS"):
            if method in declared:
                continue
            response = client.request(method, _concrete(path))
            if response.status_code != 405 or _allowed(response) != declared:
                wrong[f"{method} {path}"] = (response.status_code, _allowed(response), declared)
            assert response.json()["error"]["code"] == "method_not_allowed"
    assert not wrong, wrong


def _operations(spec):  # type: ignore[no-untyped-def]
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            if method in HTTP_METHODS:
                yield f"{method.upper()} {path}", operation


def test_every_operation_declares_its_error_responses_with_the_error_body(client) -> None:  # type: ignore[no-untyped-def]
    spec = client.app.openapi()
    assert set(spec["components"]["schemas"]["ErrorBody"]["required"]) == {"error"}
    missing = {}
    for label, operation in _operations(spec):
        has_input = bool(operation.get("parameters") or operation.get("requestBody"))
        expected = {"422", "404"} if has_input else set()
        if operation["x-required-scope"] != "public":
            expected |= {"401", "403"}
        if operation.get("requestBody"):
            expected.add("413")
        declared = operation["responses"]
        errors = {s for s in declared if s.startswith(("4", "5"))}
        for status in errors:
            content = declared[status]["content"]["application/json"]["schema"]
            assert content == {"$ref": "#/components/schemas/ErrorBody"}, (label, status)
        if expected - errors:
            missing[label] = sorted(expected - errors)
    assert not missing, missing


def test_the_login_declares_its_refusals(client) -> None:  # type: ignore[no-untyped-def]
    login = client.app.openapi()["paths"]["/api/v1/auth/login"]["post"]
    assert {"401", "422", "429"} <= set(login["responses"])


def test_a_body_that_is_not_utf8_is_a_validation_error(as_admin) -> None:  # type: ignore[no-untyped-def]
    response = as_admin.post(
        "/api/v1/cohorts", content=b"\xebA\xef/", headers={"Content-Type": "application/json"}
    )
    assert response.status_code == 422
    assert response.json()["error"]["code"] == "validation_error"


@pytest.mark.parametrize("sent", ["true", 1, 0, "yes"])
def test_a_boolean_in_a_body_is_true_or_false_only(as_admin, world, sent) -> None:  # type: ignore[no-untyped-def]
    """schemathesis' negative_data_rejection: `include_unrated: "true"` built a reference."""
    body = {"name": "v", "cohort_ids": [world.cohort.id], "include_unrated": sent}
    response = as_admin.post("/api/v1/references/builds", json=body)
    assert response.status_code == 422, response.text
    error = response.json()["error"]
    assert error["code"] == "validation_error", error  # not the build's own refusal further on
    assert error["details"][0]["location"] == ["body", "include_unrated"]
