"""The one mapping from failures to the error body {"error": {"code", "message", "details"}}."""

from __future__ import annotations

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DataError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from forceskill.api.security_headers import COMMON_HEADERS, OTHER_POLICY
from forceskill.services.errors import DomainError

log = logging.getLogger(__name__)


def error_response(status: int, code: str, message: str, details: object = None) -> JSONResponse:
    body = {"error": {"code": code, "message": message, "details": details}}
    return JSONResponse(status_code=status, content=body)


def _validation_details(exc: RequestValidationError) -> list[dict[str, object]]:
    return [
        {"location": [str(p) for p in e.get("loc", ())], "message": e.get("msg", "")}
        for e in exc.errors()
    ]


def install_error_handlers(app: FastAPI) -> None:
    """Map domain errors, validation errors, HTTP errors and crashes to the error body; call
    before `install_security_headers`, so the crash guard sits inside the headers."""

    @app.exception_handler(DomainError)
    async def _domain(_: Request, exc: DomainError) -> JSONResponse:
        response = error_response(exc.status_code, exc.code, exc.message, exc.details)
        if exc.retry_after_s is not None:
            response.headers["Retry-After"] = str(exc.retry_after_s)
        return response

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        details = _validation_details(exc)
        first = details[0] if details else {"location": [], "message": "invalid request"}
        where = ".".join(str(p) for p in first["location"])  # type: ignore[union-attr]
        message = f"invalid request: {where}: {first['message']}"
        return error_response(422, "validation_error", message, details)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 400:
            # FastAPI's only 400: a body it could not read as its content type (not UTF-8, a
            # broken form); like any other invalid payload, a 422.
            message = f"invalid request: body: {exc.detail}"
            return error_response(422, "validation_error", message)
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        response = error_response(exc.status_code, code, str(exc.detail))
        response.headers.update(exc.headers or {})  # a 405's Allow (api/methods.py is first)
        return response

    @app.exception_handler(OverflowError)
    @app.exception_handler(DataError)
    async def _out_of_range(_: Request, exc: Exception) -> JSONResponse:
        # An id or number too large for the database's integers (64-bit on SQLite, 32-bit ids
        # on PostgreSQL) cannot name a row; the transaction has been rolled back. Validation
        # refuses NULs in text; should one still reach PostgreSQL, psycopg's DataError says
        # "cannot contain NUL (0x00) bytes", and the answer says so rather than "a number".
        if "NUL (0x00)" in str(getattr(exc, "orig", "")):
            message = "a text in the request contains a NUL character (U+0000), which is refused"
            return error_response(422, "validation_error", message)
        return error_response(422, "validation_error", "a number in the request is out of range")

    @app.exception_handler(Exception)
    async def _outermost(_: Request, exc: Exception) -> JSONResponse:
        # Starlette runs this in its ServerErrorMiddleware, outside every middleware: a crash
        # CrashGuard did not see (one in a middleware outside it) is answered here, and the
        # security headers are set on the answer itself, since no middleware is left to.
        log.exception("unhandled error outside the crash guard", exc_info=exc)
        return _with_security_headers(internal_error())

    app.add_middleware(CrashGuard)


def internal_error() -> JSONResponse:
    """The 500 answer of a crash: the error body, naming nothing of the failure."""
    return error_response(500, "internal_error", "the server failed; this is logged")


def _with_security_headers(response: JSONResponse) -> JSONResponse:
    """``response`` with the headers SecurityHeaders gives every non-page answer."""
    response.headers.update(COMMON_HEADERS | {"content-security-policy": OTHER_POLICY})
    return response


class CrashGuard:
    """Pure ASGI: a crash becomes the 500 error body, sent as a normal response.

    Starlette's own handler for ``Exception`` sits outside every middleware (so its 500 lacks
    the security headers) and re-raises after sending it, which makes uvicorn drop the
    keep-alive connection. Installed inside the security headers, this answers the crash like
    any other error and returns, so the connection stays usable; the traceback is logged. A
    crash after the response has started cannot be answered and is raised on.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def tracking_send(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except Exception as exc:
            if started:
                raise
            log.exception("unhandled error", exc_info=exc)
            await internal_error()(scope, receive, send)
