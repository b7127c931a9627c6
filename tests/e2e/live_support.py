"""Helpers of the live page's browser tests: a pseudo-terminal that never writes, and the REST
calls tests use to set up and clean up."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def silent_pty() -> Iterator[str]:
    """A real pseudo-terminal whose other end never writes: a scalpel port with nothing on it."""
    master, slave = os.openpty()
    try:
        yield os.ttyname(slave)
    finally:
        os.close(slave)
        os.close(master)


def api(page, method: str, path: str, body: dict | None = None):  # type: ignore[no-untyped-def]
    """A REST call with the page's session cookie and CSRF token; returns the response."""
    origin = page.evaluate("() => location.origin")
    me = page.request.get(origin + "/api/v1/auth/status").json()["user"]
    return page.request.fetch(
        f"{origin}/api/v1{path}",
        method=method,
        data=body,
        headers={"X-CSRF-Token": me["csrf_token"]},
    )


def live_sessions(page, trial_id: int) -> list[int]:  # type: ignore[no-untyped-def]
    """Ids of the sessions still recording into the trial."""
    sessions = api(page, "GET", f"/ingest/sessions?trial_id={trial_id}")
    return [s["id"] for s in sessions.json() if s["live"]] if sessions.ok else []


def stop_live_sessions(page, trial_id: int) -> None:  # type: ignore[no-untyped-def]
    """Stop whatever still records into the trial and wait until it has ended, so its emulator
    no longer counts against the account's limit (a test's cleanup; errors are ignored)."""
    for session_id in live_sessions(page, trial_id):
        api(page, "POST", f"/ingest/sessions/{session_id}/stop")
    deadline = time.monotonic() + 60
    while live_sessions(page, trial_id) and time.monotonic() < deadline:
        time.sleep(0.1)


def tare_once_streaming(page, session_id: int) -> None:  # type: ignore[no-untyped-def]
    """Tare a session started through the API once it streams (at rest): the emulated trainee
    cuts only after the tare, as the live page's guided start does it."""
    deadline = time.monotonic() + 60
    while api(page, "GET", f"/ingest/sessions/{session_id}").json()["samples"] < 30:
        assert time.monotonic() < deadline, "the session never streamed"
        time.sleep(0.1)
    tared = api(page, "POST", f"/ingest/sessions/{session_id}/tare")
    assert tared.ok, tared.text()
