"""A real server process on a fresh SQLite file with the demo set up, and Debian chromium."""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ARTIFACTS = Path(os.environ.get("FORCESKILL_TEST_ARTIFACTS", "test-artifacts"))
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip


@dataclass
class DemoServer:
    url: str
    passwords: dict[str, str]
    process: subprocess.Popen[str]
    output: list[str] = field(default_factory=list)  # everything it printed, for diagnosis


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@contextmanager
def serving_demo(forceskill: list[str], folder: Path, env: dict[str, str]) -> Iterator[DemoServer]:
    """Run ``<forceskill> demo`` in ``folder`` on a free port until it serves; stop it on exit.

    Reads the printed demo passwords and keeps draining its output (so it never blocks on a full
    pipe) into ``DemoServer.output``.
    """
    process = subprocess.Popen(
        [*forceskill, "demo", "--port", str(_free_port())],
        cwd=folder,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    passwords: dict[str, str] = {}
    output: list[str] = []
    url = None
    deadline = time.monotonic() + 300  # the demo fits 18 reference trials first: slow under load
    assert process.stdout is not None
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if not line:
            break
        output.append(line)
        match = re.match(r"\s+(\S+@\S+)\s+(\S+)$", line)
        if match:
            passwords[match.group(1)] = match.group(2)
        if "serving on" in line:
            url = line.rsplit(" ", 1)[1].strip()
        if "Uvicorn running" in line:
            break
    if url is None:
        process.kill()
        pytest.fail("forceskill demo did not start:\n" + "".join(output))
    threading.Thread(target=lambda: output.extend(process.stdout), daemon=True).start()
    try:
        yield DemoServer(url=url, passwords=passwords, process=process, output=output)
    finally:
        process.terminate()
        process.wait(timeout=20)


@pytest.fixture(scope="session")
def demo_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DemoServer]:
    """`forceskill demo` exactly as the README runs it, in its own folder and port."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("FORCESKILL_")}
    forceskill = [sys.executable, "-m", "forceskill.cli"]
    with serving_demo(forceskill, tmp_path_factory.mktemp("demo"), env) as server:
        yield server


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).exists():
        pytest.fail("Debian chromium is missing: run ./scripts/test, which installs it")
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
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
