"""One statement PUT to the learning record store by its id (xAPI 1.0.3 communication 2.1.1).

PUT /statements?statementId=<id> is idempotent: an LRS that already holds an equal statement
answers 204 again, so a resend after a crash stores nothing twice.
"""

from __future__ import annotations

import base64
import json
import urllib.error
import urllib.request
from dataclasses import dataclass
from typing import Any, Literal
from urllib.parse import quote

from forceskill.services.xapi.config import XapiConfig

XAPI_VERSION = "1.0.3"
# the statement itself is refused (invalid, too large, a different one under its id): sending
# it again cannot help. xAPI names 400 for an invalid statement; ralph answers FastAPI's 422.
REFUSALS = (400, 409, 413, 422)
Outcome = Literal["acknowledged", "rejected", "failed"]


@dataclass(frozen=True)
class Delivery:
    """What the LRS made of one statement, with its reason when not acknowledged."""

    outcome: Outcome
    reason: str = ""


def _request(config: XapiConfig, statement: dict[str, Any]) -> urllib.request.Request:
    url = f"{config.endpoint}statements?statementId={quote(statement['id'])}"
    credentials = f"{config.username}:{config.password}".encode()
    return urllib.request.Request(
        url,
        data=json.dumps(statement, separators=(",", ":"), allow_nan=False).encode(),
        method="PUT",
        headers={
            "Content-Type": "application/json",
            "X-Experience-API-Version": XAPI_VERSION,
            "Authorization": "Basic " + base64.b64encode(credentials).decode("ascii"),
        },
    )


def put_statement(config: XapiConfig, statement: dict[str, Any]) -> Delivery:
    """Send one statement; acknowledged on a 2xx, rejected on a refusal, failed otherwise."""
    try:
        with urllib.request.urlopen(_request(config, statement), timeout=config.timeout_s):
            return Delivery("acknowledged")
    except urllib.error.HTTPError as exc:
        detail = exc.read(300).decode("utf-8", "replace")
        outcome: Outcome = "rejected" if exc.code in REFUSALS else "failed"
        return Delivery(outcome, f"HTTP {exc.code}: {detail}")
    except (OSError, TimeoutError) as exc:  # refused, reset, timed out, unresolvable
        return Delivery("failed", f"{type(exc).__name__}: {exc}")
