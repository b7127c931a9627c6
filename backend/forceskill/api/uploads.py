"""Request bodies that may be JSON (a pydantic model) or CSV text, with one size limit and one
set of error messages for both."""

from __future__ import annotations

import json
from typing import Any, TypeVar

from fastapi import Request
from pydantic import BaseModel, ValidationError

from forceskill.services.errors import InvalidInput, PayloadTooLarge

M = TypeVar("M", bound=BaseModel)


def json_or_csv_body(model: type[BaseModel], csv_columns: str) -> dict[str, Any]:
    """The OpenAPI request body of a route that reads `read_json_or_csv` (for `openapi_extra`)."""
    return {
        "requestBody": {
            "required": True,
            "content": {
                "application/json": {"schema": model.model_json_schema()},
                "text/csv": {"schema": {"type": "string", "description": csv_columns}},
            },
        }
    }


async def read_json_or_csv(request: Request, model: type[M]) -> M | str:
    """The body as a validated `model` (application/json) or as CSV text (text/csv).

    Raises PayloadTooLarge beyond FORCESKILL_MAX_UPLOAD_BYTES (also for bodies sent without a
    length) and InvalidInput for another media type, non-UTF-8 text, or malformed, too deeply
    nested or invalid JSON.
    """
    body = await request.body()
    limit = request.app.state.settings.max_upload_bytes
    if len(body) > limit:
        raise PayloadTooLarge(f"the upload exceeds {limit} bytes; split it")
    media = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if media == "text/csv":
        try:
            return body.decode("utf-8")
        except UnicodeDecodeError:
            raise InvalidInput("the CSV is not UTF-8 text") from None
    if media != "application/json":
        raise InvalidInput("send the body as application/json or text/csv")
    try:
        return model.model_validate(parse_json(body))
    except ValidationError as exc:
        raise InvalidInput(
            "the JSON does not match the schema",
            details=[{"location": list(e["loc"]), "message": e["msg"]} for e in exc.errors()],
        ) from None


def parse_json(body: bytes) -> Any:
    """The JSON value of a UTF-8 body; InvalidInput for other bytes, bad syntax or a nesting
    too deep for the parser (which would otherwise raise RecursionError, a 500)."""
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InvalidInput(f"the JSON is not UTF-8 text (byte {exc.start})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInput(f"malformed JSON: {exc.msg} at line {exc.lineno}") from None
    except RecursionError:
        raise InvalidInput("the JSON is nested too deeply") from None
