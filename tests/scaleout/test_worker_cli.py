"""`forceskill worker` without a broker is refused with a clear message (a real process): the
embedded server runs its jobs itself."""

from __future__ import annotations

import os
import subprocess
import sys


def test_worker_without_a_broker_says_the_server_runs_jobs_itself(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("FORCESKILL_")}
    env["FORCESKILL_DATABASE_URL"] = f"sqlite:///{tmp_path / 'w.db'}"
    done = subprocess.run(
        [sys.executable, "-m", "forceskill.cli", "worker"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 2
    assert "FORCESKILL_BROKER_URL is not set" in done.stderr
    assert "`forceskill serve` runs the jobs in its own process" in done.stderr
    assert not (tmp_path / "w.db").exists()  # refused before touching anything


def test_worker_threads_are_bounded(tmp_path):
    env = os.environ | {"FORCESKILL_BROKER_URL": "redis://127.0.0.1:6379/0"}
    done = subprocess.run(
        [sys.executable, "-m", "forceskill.cli", "worker", "--threads", "99"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 2 and "--threads: must be a whole number from 1 to 16" in done.stderr
