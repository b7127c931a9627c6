"""A plain, non-editable wheel install in a fresh venv, run from another folder: it serves pages,
migrates, and its demo trainee records a trial with the emulated scalpel that gets fitted."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest
from tests.e2e.conftest import DemoServer
from tests.packaging.conftest import clean_env, run

pytestmark = pytest.mark.timeout(900)

TRAINEE = "trainee@forceskill.local"


def test_the_venv_holds_the_wheel_and_nothing_of_the_checkout_or_the_system(
    wheel_venv: Path, elsewhere: Path
) -> None:
    python = str(wheel_venv / "bin" / "python")
    located = run(
        [python, "-c", "import forceskill; print(forceskill.__file__)"],
        cwd=elsewhere, env=clean_env(),
    ).stdout  # fmt: skip
    assert located.startswith(str(wheel_venv)), "the test must exercise the wheel"
    leaked = run(
        [python, "-c", "import importlib.util as u; print(u.find_spec('pytest') is None)"],
        cwd=elsewhere, env=clean_env(),
    ).stdout  # fmt: skip
    assert leaked.strip() == "True", "the venv must not see another environment's packages"


def test_wheel_install_serves_pages_and_migrates(wheel_demo: DemoServer, elsewhere: Path) -> None:
    with httpx.Client(base_url=wheel_demo.url, timeout=10) as client:
        assert client.get("/api/v1/health").status_code == 200
        for path, marker in (("/login", "login-form"), ("/vendor/plotly.min.js", "plotly")):
            assert marker in client.get(path).text
    assert (elsewhere / "forceskill.db").exists()


def test_the_demo_trainee_records_a_fitted_trial_with_the_emulated_scalpel(
    wheel_demo: DemoServer, user_cache: Path
) -> None:
    with httpx.Client(base_url=wheel_demo.url + "/api/v1", timeout=60) as client:
        login = client.post(
            "/auth/login", json={"email": TRAINEE, "password": wheel_demo.passwords[TRAINEE]}
        )
        assert login.status_code == 200, login.text
        client.headers["X-CSRF-Token"] = login.json()["csrf_token"]
        ports = client.get("/ingest/ports").json()
        assert "emulator" in [port["device"] for port in ports], ports

        trial = client.post("/trials", json={"subject_id": login.json()["subject_id"]})
        assert trial.status_code == 201, trial.text
        trial_id = trial.json()["id"]
        started = client.post("/ingest/sessions", json={"trial_id": trial_id, "port": "emulator"})
        assert started.status_code == 201, started.text + "".join(wheel_demo.output)
        # scalpel-emu was compiled on first use into the (empty) user cache, not the venv
        assert list(user_cache.glob("forceskill/scalpel-emu-*/scalpel-emu"))
        # the emulated trainee cuts once tared at rest, as the live page's guided start does
        session_id = started.json()["id"]
        deadline = time.monotonic() + 60  # a guard against hanging, not a measurement
        while client.get(f"/ingest/sessions/{session_id}").json()["samples"] < 30:
            assert time.monotonic() < deadline, "".join(wheel_demo.output[-40:])
            time.sleep(0.1)
        tared = client.post(f"/ingest/sessions/{session_id}/tare")
        assert tared.status_code == 200, tared.text

        body = trial.json()
        deadline = time.monotonic() + 600  # a guard against hanging, not a measurement
        while body["status"] != "fitted" and time.monotonic() < deadline:
            time.sleep(1)
            body = client.get(f"/trials/{trial_id}").json()
        assert body["status"] == "fitted", (body, "".join(wheel_demo.output[-40:]))
        assert body["incision_count"] == 12
        session = client.get(f"/ingest/sessions?trial_id={trial_id}").json()[0]
        assert session["samples"] > 0 and session["state"] != "failed", session
