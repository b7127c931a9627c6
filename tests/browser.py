"""Debian chromium driven by Playwright: one browser per test session, shared by the e2e and the
packaging tests (one sync Playwright per thread: a second instance would refuse to start)."""

from __future__ import annotations

import os
import re
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ARTIFACTS = Path(os.environ.get("FORCESKILL_TEST_ARTIFACTS", "test-artifacts"))
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip


EXPECT_TIMEOUT_MS = 30_000
"""How long an ``expect`` waits for its condition: Playwright's 5 s default failed a passing
test on a loaded machine (the admin page's user table); a met condition returns at once."""


@pytest.fixture(scope="session")
def playwright_driver() -> Iterator[object]:
    """The one sync Playwright of the session (every browser is launched from it)."""
    from playwright.sync_api import expect, sync_playwright

    expect.set_options(timeout=EXPECT_TIMEOUT_MS)

    if not Path(CHROMIUM).exists():
        pytest.fail("Debian chromium is missing: run ./scripts/test, which installs it")
    with sync_playwright() as playwright:
        yield playwright


@pytest.fixture(scope="session")
def browser(playwright_driver) -> Iterator[object]:  # type: ignore[no-untyped-def]
    browser = playwright_driver.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
    yield browser
    browser.close()


@pytest.fixture(scope="session")
def camera_browser(playwright_driver, tmp_path_factory) -> Iterator[object]:  # type: ignore[no-untyped-def]
    """A second chromium whose camera is a clip made here (a YUV4MPEG2 file, looped), granted
    without asking, and whose videos play without a gesture; the other tests keep `browser`."""
    from tests.media_clips import make_y4m

    clip = make_y4m(tmp_path_factory.mktemp("camera") / "camera.y4m", seconds=4.0, fps=25)
    args = [
        *CHROMIUM_ARGS,
        "--use-fake-device-for-media-stream",
        "--use-fake-ui-for-media-stream",
        f"--use-file-for-fake-video-capture={clip}",
        "--autoplay-policy=no-user-gesture-required",
    ]
    browser = playwright_driver.chromium.launch(executable_path=CHROMIUM, args=args)
    yield browser
    browser.close()


FUNCTION_SOURCE = re.compile(r"^\s*(async\s+)?(function\b|\([\w\s,{}=]*\)\s*=>|\w+\s*=>)")


def csp_safe_wait_for_function(page) -> None:  # type: ignore[no-untyped-def]
    """Playwright polls a bare-expression predicate with eval, which the pages' CSP refuses
    (script-src 'self'); a function predicate is not eval'd, so wrap bare expressions."""
    wait = page.wait_for_function

    def wait_for_function(expression: str, **kwargs):  # type: ignore[no-untyped-def]
        if not FUNCTION_SOURCE.match(expression):
            expression = f"() => ({expression})"
        return wait(expression, **kwargs)

    page.wait_for_function = wait_for_function


@pytest.fixture
def page(browser):  # type: ignore[no-untyped-def]
    """A fresh page that fails the test on any console error or uncaught page error."""
    yield from checked_page(browser)


@pytest.fixture
def camera_page(camera_browser):  # type: ignore[no-untyped-def]
    """A fresh page of `camera_browser`, failing the test on any console error as `page` does."""
    yield from checked_page(camera_browser)


def checked_page(browser) -> Iterator[object]:  # type: ignore[no-untyped-def]
    """A page in a context of its own; afterwards, any unexpected console error fails."""
    context = browser.new_context(viewport={"width": 1280, "height": 800})
    page = context.new_page()
    csp_safe_wait_for_function(page)
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.expected_errors = []
    yield page
    context.close()
    unexpected = [e for e in errors if not any(x in e for x in page.expected_errors)]
    assert unexpected == [], f"console errors: {unexpected}"


def screenshot(page, name: str) -> None:  # type: ignore[no-untyped-def]
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"), full_page=True)


def release(page, route) -> None:  # type: ignore[no-untyped-def]
    """Let a held request (a Playwright route) through and give the page's script time to handle
    its answer: a page that drops a stale answer shows no change to wait for, one that does not
    shows the old answer by the time this returns."""
    with page.expect_response(lambda r: r.request == route.request) as answer:
        route.continue_()
    answer.value.finished()
    _settle(page)


def _settle(page) -> None:  # type: ignore[no-untyped-def]
    page.evaluate("() => new Promise((done) => setTimeout(done, 250))")


class StaleAnswer:
    """The first GET matching ``pattern``, answered by the server when it was asked (so it says
    what was true then) and held until :meth:`deliver`; later requests pass through."""

    def __init__(self, page, pattern: str) -> None:  # type: ignore[no-untyped-def]
        self.page, self.pattern = page, pattern
        self.asked = False
        self.route = self.answer = None
        page.route(pattern, self._handle)

    def _handle(self, route) -> None:  # type: ignore[no-untyped-def]
        if route.request.method != "GET" or self.asked:
            route.continue_()
            return
        self.asked = True  # before fetching: another request's handler may run meanwhile
        self.answer = route.fetch()
        self.route = route

    def wait_held(self, timeout_s: float = 30.0) -> None:
        """Wait until the first request is held (Playwright runs the handler meanwhile)."""
        deadline = time.monotonic() + timeout_s
        while self.route is None and time.monotonic() < deadline:
            self.page.wait_for_timeout(50)
        assert self.route is not None, f"no request to {self.pattern} was held"

    def deliver(self) -> None:
        """Give the held answer now, let the page handle it (see :func:`release`), unroute."""
        self.wait_held()
        with self.page.expect_response(lambda r: r.request == self.route.request):
            self.route.fulfill(response=self.answer)
        _settle(self.page)
        self.page.unroute(self.pattern)
