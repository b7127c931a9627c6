"""A real server process on a fresh SQLite file with the demo set up, and Debian chromium."""

from __future__ import annotations

import os
import re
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
from tests.browser import screenshot

__all__ = ["screenshot"]  # the e2e tests import it from here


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
        try:  # a heavy read in flight holds the graceful stop; its result is nobody's now
            process.wait(timeout=60)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture(scope="session")
def demo_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DemoServer]:
    """`forceskill demo` exactly as the README runs it, in its own folder and port."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("FORCESKILL_")}
    forceskill = [sys.executable, "-m", "forceskill.cli"]
    with serving_demo(forceskill, tmp_path_factory.mktemp("demo"), env) as server:
        yield server
