"""A plain, non-editable wheel install serves pages and migrates, run from another folder."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.timeout(600)
def test_wheel_install_serves_pages_and_migrates(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(ROOT)],
        check=True,
    )
    wheel = next(wheels.glob("forceskill-*.whl"))
    venv = tmp_path / "venv"
    # System site packages provide the dependencies offline; forceskill itself comes from the wheel.
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run(
        [str(python), "-m", "pip", "install", "-q", "--no-deps", "--force-reinstall", str(wheel)],
        check=True,
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    located = subprocess.run(
        [str(python), "-c", "import forceskill; print(forceskill.__file__)"],
        cwd=elsewhere, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert str(venv) in located, "the test must exercise the wheel, not the checkout"

    port = _free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("FORCESKILL_")}
    server = subprocess.Popen(
        [str(venv / "bin" / "forceskill"), "demo", "--port", str(port)],
        cwd=elsewhere, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                with urllib.request.urlopen(base + "/api/v1/health", timeout=2) as response:
                    assert response.status == 200
                    break
            except OSError:
                time.sleep(0.5)
        else:
            pytest.fail("the installed forceskill demo did not start")
        for path, marker in (("/login", b"login-form"), ("/vendor/plotly.min.js", b"plotly")):
            with urllib.request.urlopen(base + path, timeout=5) as response:
                assert marker in response.read()
        assert (elsewhere / "forceskill.db").exists()
    finally:
        server.terminate()
        server.wait(timeout=20)
