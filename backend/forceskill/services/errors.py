"""Domain errors raised by services; each carries its HTTP status and is mapped once in `api`."""

from __future__ import annotations

from typing import Any


class DomainError(Exception):
    """A failure a client can act on: status, stable code, human message, optional details."""

    status_code = 400
    code = "bad_request"
    retry_after_s: int | None = None
    """Seconds after which the same request may succeed (sent as ``Retry-After``), if known."""

    def __init__(self, message: str, details: Any = None) -> None:
        super().__init__(message)
        self.message = message
        self.details = details


class NotAuthenticated(DomainError):
    status_code = 401
    code = "not_authenticated"


class Forbidden(DomainError):
    status_code = 403
    code = "forbidden"


class NotFound(DomainError):
    status_code = 404
    code = "not_found"


class Conflict(DomainError):
    status_code = 409
    code = "conflict"


class PayloadTooLarge(DomainError):
    status_code = 413
    code = "payload_too_large"


class InvalidInput(DomainError):
    """The payload parsed but its content is unusable (bad CSV, unequal profiles, ...)."""

    status_code = 422
    code = "invalid_input"


class TooManyRequests(DomainError):
    status_code = 429
    code = "too_many_requests"


class ServiceUnavailable(DomainError):
    """A shared service the request needs (the broker) is unreachable; nothing was changed
    unless the message says otherwise, and the same request may be sent again later."""

    status_code = 503
    code = "service_unavailable"
