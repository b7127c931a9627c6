"""schemathesis with every check for 5 minutes against a live demo server (issue 21 row 10).

Run: ``python3 scripts/schemathesis_nightly.py [--seconds 300] [--role admin] [--out DIR]``.

It starts ``forceskill demo`` on a fresh SQLite database and a free port, logs in as the demo
account of ``--role``, makes a token with every scope of that role, and runs the same
schemathesis command as ``tests/api/test_schemathesis.py`` (every check of ``--checks all`` but
the 10 s response-time limit; every operation but the three slow robot experiments, tokens and
users included; positive and negative data; all phases) until ``--seconds`` are spent, with the
hooks that keep the run's own token and account from being revoked or demoted. It prints the
distinct failures per check and the errors (JSON), and exits 1 if there is any failure other
than positive-data acceptance (rules JSON Schema cannot state, as in the test) or any error;
the NDJSON report and schemathesis' own output stay in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.api import fuzzing

SCOPES = {
    "admin": ["admin", "ingest", "read", "robot", "write"],
    "instructor": ["ingest", "read", "robot", "write"],
    "trainee": ["ingest", "read", "robot", "write"],
}


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _post(url: str, body: dict[str, Any], headers: dict[str, str]) -> tuple[dict[str, Any], Any]:
    request = urllib.request.Request(
        url, data=json.dumps(body).encode(), method="POST",
        headers={"Content-Type": "application/json", **headers},
    )  # fmt: skip
    with urllib.request.urlopen(request, timeout=60) as response:
        return json.loads(response.read()), response.headers


def start_demo(folder: Path) -> tuple[subprocess.Popen[bytes], str, dict[str, str]]:
    """`forceskill demo` on a fresh database; the process, its URL and the demo passwords.

    Its output goes to a file (``demo.log``), read for the passwords: a pipe nobody drains
    would block the server once its access log fills it.
    """
    port = _free_port()
    log = folder / "demo.log"
    command = [sys.executable, "-m", "forceskill.cli", "demo", "--port", str(port)]
    command += ["--database", str(folder / "nightly.db")]
    with log.open("wb") as output:
        process = subprocess.Popen(command, cwd=folder, stdout=output, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    while True:
        if process.poll() is not None:
            raise RuntimeError(f"forceskill demo exited: {log.read_text()[-2000:]}")
        try:
            urllib.request.urlopen(f"{url}/api/v1/health", timeout=5).close()
            break
        except OSError:
            time.sleep(0.5)
    passwords = {}
    for line in log.read_text().splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0].endswith("@forceskill.local"):
            passwords[parts[0].split("@")[0]] = parts[1]
    return process, url, passwords


def token_for(url: str, role: str, password: str) -> fuzzing.Credential:
    """Log in as the demo `role` and make a token with every scope of that role."""
    email = f"{role}@forceskill.local"
    me, headers = _post(f"{url}/api/v1/auth/login", {"email": email, "password": password}, {})
    cookie = headers["set-cookie"].split(";", 1)[0]
    made, _ = _post(
        f"{url}/api/v1/tokens",
        {"name": "schemathesis nightly", "scopes": SCOPES[role]},
        {"Cookie": cookie, "X-CSRF-Token": me["csrf_token"]},
    )
    return fuzzing.Credential(token=made["token"], token_id=made["id"], user_id=me["id"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=300)
    parser.add_argument("--role", choices=sorted(SCOPES), default="admin")
    parser.add_argument("--out", type=Path, default=None, help="report folder (default: temp)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="schemathesis-nightly-") as temp:
        out = args.out or Path(temp)
        out.mkdir(parents=True, exist_ok=True)
        process, url, passwords = start_demo(Path(temp))
        try:
            credential = token_for(url, args.role, passwords[args.role])
            bounds = ["--max-time", str(args.seconds)]
            started = time.monotonic()
            code, found = fuzzing.run(url, credential, out, bounds)
            elapsed = time.monotonic() - started
        finally:
            process.terminate()
            process.wait(60)
        summary = {
            "role": args.role,
            "seconds": round(elapsed, 1),
            "schemathesis_exit": code,
            "failures_per_check": fuzzing.counts(found),
            "errors": fuzzing.errors(out / "events.ndjson"),
            "failures": [f"{f.check} {f.operation} [{f.status}] {f.title}" for f in found],
        }
        print(json.dumps(summary, indent=2))
        if args.out is None:
            print("(the report was in a temporary folder; --out DIR keeps it)", file=sys.stderr)
    failed = [f for f in found if f.check not in fuzzing.REPORTED_ONLY]
    return 1 if failed or summary["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
