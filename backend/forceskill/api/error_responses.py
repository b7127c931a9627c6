"""The error responses each operation declares in OpenAPI, by class, with the one error body.

Every failure has the body ``{"error": {"code", "message", "details"}}`` (`api/errors.py`), so
the spec documents it once (``ErrorBody``) and adds it to each operation by what the operation
is, read off the generated spec: a credential can be missing or lack the scope (401, 403) on
every operation that is not public; any input can name a row the caller cannot see (404) or
break a rule (422); a state change or a read of a fit or reference that is not there yet can
conflict (409); a body can be too large (413); a job's submission can find the broker down
(503). Routes with refusals of their own (the login's 401 and 429) declare them in their
decorator with `declare`, and get the same body.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI

from forceskill.api.deps import PUBLIC
from forceskill.api.schemas.common import ErrorBody, ErrorDetail

ERROR_SCHEMA = {"$ref": "#/components/schemas/ErrorBody"}
DESCRIPTIONS = {
    401: "No valid credential",
    403: "The credential's scope or the account's role does not allow this",
    404: "No such row, or one the caller may not see",
    409: "Conflicts with the stored state (a duplicate, a fit or reference not there yet)",
    412: "A tus request without Tus-Resumable: 1.0.0",
    413: "The body is larger than FORCESKILL_MAX_UPLOAD_BYTES",
    415: "A tus PATCH whose Content-Type is not application/offset+octet-stream",
    416: "The Range lies outside the video (Content-Range names its size)",
    422: "The request is invalid",
    429: "Too many: failed logins backing off, or a limit reached (the message says which)",
    503: "A service the request needs (the broker) is unreachable",
}
STATE_CHANGES = frozenset({"post", "put", "patch", "delete"})


def declare(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """A route decorator's ``responses=`` for refusals its class does not already imply."""
    return {
        status: {"model": ErrorBody, "description": DESCRIPTIONS[status]} for status in statuses
    }


def error_statuses(method: str, operation: dict[str, Any]) -> set[int]:
    """The error statuses an operation can answer, from its kind (pure: the spec's operation)."""
    has_input = bool(operation.get("parameters") or operation.get("requestBody"))
    statuses = {404, 422} if has_input else set()
    if operation.get("x-required-scope") != PUBLIC:
        statuses |= {401, 403, 422}
        if method in STATE_CHANGES or has_input:
            statuses.add(409)
    if operation.get("requestBody"):
        statuses.add(413)
    if "202" in operation.get("responses", {}):
        statuses.add(503)
    return statuses


def add_error_responses(spec: dict[str, Any]) -> None:
    """Declare every operation's error responses in `spec`, all with the ``ErrorBody`` schema."""
    schemas = spec.setdefault("components", {}).setdefault("schemas", {})
    schemas.pop("HTTPValidationError", None)
    schemas.pop("ValidationError", None)
    schemas["ErrorDetail"] = ErrorDetail.model_json_schema()
    schemas["ErrorBody"] = ErrorBody.model_json_schema(ref_template="#/components/schemas/{model}")
    schemas["ErrorBody"].pop("$defs", None)
    for operations in spec["paths"].values():
        for method, operation in operations.items():
            if not isinstance(operation, dict) or "responses" not in operation:
                continue
            responses = operation["responses"]
            declared = {int(s) for s in responses if s[0] in "45"}
            for status in sorted(error_statuses(method, operation) | declared):
                described = responses.get(str(status), {}).get("description")
                responses[str(status)] = {
                    "description": described or DESCRIPTIONS[status],
                    "content": {"application/json": {"schema": ERROR_SCHEMA}},
                }


def document_error_responses(app: FastAPI) -> None:
    """Have `app.openapi()` declare the error responses of every operation (built once)."""
    generate = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            add_error_responses(generate())
        return app.openapi_schema  # type: ignore[return-value]

    app.openapi = openapi  # type: ignore[method-assign]
