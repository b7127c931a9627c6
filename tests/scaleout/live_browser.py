"""Chromium on a scale-out server's live page: logging in, and knowing when the page's socket is
subscribed to the trial's Redis channel (probes published as a third process would)."""

from __future__ import annotations

import json
import time

import redis
from tests import factories
from tests.scaleout.servers import ServerProcess

from forceskill.services.broker.live import encode_envelope, live_channel


def browser_login(page, server: ServerProcess, email: str) -> None:  # type: ignore[no-untyped-def]
    """Log ``email`` in on ``server``'s login page (the test accounts' password)."""
    page.goto(server.url + "/login")
    page.get_by_label("Email").fill(email)
    page.get_by_label("Password").fill(factories.PASSWORD)
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url(lambda url: "/login" not in url)


def record_frames(page) -> list[dict]:  # type: ignore[no-untyped-def]
    """Every JSON message the page's WebSockets receive from now on (appended as they come)."""
    frames: list[dict] = []
    page.on("websocket", lambda ws: ws.on("framereceived", lambda f: frames.append(json.loads(f))))
    return frames


def open_live_page(page, server: ServerProcess, trial: int, client: redis.Redis, prefix: str):  # type: ignore[no-untyped-def]
    """Open the live page of ``trial`` on ``server`` and return its frames once its socket gets
    what is published on the trial's channel (so nothing published later is missed)."""
    frames = record_frames(page)
    page.goto(f"{server.url}/live?trial={trial}")
    page.wait_for_function("() => window.forceskillLive.messages > 0", timeout=60_000)
    channel = live_channel(prefix, trial)
    deadline = time.monotonic() + 120
    n = 0
    while not any(f["type"] == "probe" for f in frames):
        assert time.monotonic() < deadline, "the server's subscriber never delivered a probe"
        n += 1
        client.publish(channel, encode_envelope("probe", n, trial, {"event": {"type": "probe"}}))
        page.wait_for_timeout(500)
    return frames
