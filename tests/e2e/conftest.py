"""A real server process on a fresh SQLite file with the demo set up, and Debian chromium."""

from __future__ import annotations

import os
import re
import shutil
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import closing, contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from tests.browser import screenshot

__all__ = ["screenshot"]  # the e2e tests import it from here


FORCESKILL = [sys.executable, "-m", "forceskill.cli"]
DEMO_DATABASE = "forceskill.db"  # where `forceskill demo` keeps its site, in its folder


@dataclass
class DemoServer:
    url: str
    passwords: dict[str, str]
    process: subprocess.Popen[str]
    output: list[str] = field(default_factory=list)  # everything it printed, for diagnosis
    pristine: Path | None = None  # the site as set up, before any test changed it


def demo_env(**settings: str) -> dict[str, str]:
    """This environment without FORCESKILL_ settings, plus ``settings``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("FORCESKILL_")}
    return env | settings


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
        try:  # a heavy read in flight holds the graceful stop; its result is nobody's now
            process.wait(timeout=60)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _jobs_settled(database: Path, within_s: float = 600.0) -> None:
    """Wait until no job of the demo's is queued or running (the reference's evidence, asked
    for when the demo built it): a copy taken then holds no job its server will never finish."""
    deadline = time.monotonic() + within_s
    with closing(sqlite3.connect(f"file:{database}?mode=ro", uri=True)) as db:
        while db.execute(
            "SELECT count(*) FROM job WHERE state IN ('queued', 'running')"
        ).fetchone()[0]:
            if time.monotonic() > deadline:
                pytest.fail(f"the demo's jobs did not finish within {within_s:.0f} s")
            time.sleep(0.2)


def _snapshot(folder: Path, into: Path) -> None:
    """Copy a serving demo's folder into ``into`` once its jobs are done: its database by
    SQLite's online backup (a consistent copy while the server runs), its other files (the
    secret key) as they are."""
    _jobs_settled(folder / DEMO_DATABASE)
    for item in folder.iterdir():
        if item.is_file() and not item.name.startswith(DEMO_DATABASE):
            shutil.copy2(item, into / item.name)
    with (
        closing(sqlite3.connect(folder / DEMO_DATABASE)) as source,
        closing(sqlite3.connect(into / DEMO_DATABASE)) as target,
    ):
        source.backup(target)


@pytest.fixture(scope="session")
def demo_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DemoServer]:
    """`forceskill demo` exactly as the README runs it, in its own folder and port; its site is
    copied once it serves and its jobs are done (``pristine``), for the tests that need a demo
    of their own."""
    folder = tmp_path_factory.mktemp("demo")
    with serving_demo(FORCESKILL, folder, demo_env()) as server:
        server.pristine = tmp_path_factory.mktemp("demo-pristine")
        _snapshot(folder, server.pristine)
        yield server


@pytest.fixture(scope="module")
def fast_demo_server(
    demo_server: DemoServer, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[DemoServer]:
    """A demo of its own whose emulated scalpel streams 8 times faster than real time
    (FORCESKILL_EMULATOR_SPEED): for the journeys that record a whole trial and wait for
    nothing a person does meanwhile (test_live's journey took 29 s in the suite, 104 s at real
    time); the ones at human speed (a tare pressed under load, a browser closed mid-trial,
    video beside the force) keep real time."""
    with serving_own_demo(
        demo_server, tmp_path_factory.mktemp("fast"), demo_env(FORCESKILL_EMULATOR_SPEED="8")
    ) as server:
        yield server


@contextmanager
def serving_own_demo(
    demo_server: DemoServer, folder: Path, env: dict[str, str]
) -> Iterator[DemoServer]:
    """``forceskill demo`` on a copy of the shared demo's site as it was set up: a fresh demo of
    its own (``env`` its settings) without importing and fitting the reference cohort again;
    the accounts' passwords are the shared demo's (the copy does not print them again)."""
    assert demo_server.pristine is not None
    shutil.copytree(demo_server.pristine, folder, dirs_exist_ok=True)
    with serving_demo(FORCESKILL, folder, env) as server:
        server.passwords = dict(demo_server.passwords) | server.passwords
        yield server
