"""A real xAPI learning record store for the tests: ralph (``ralph-malph``, its LRS server on
the filesystem backend) in a venv of its own, on a free port, read back over HTTP.

ralph pins its own FastAPI (0.114), older than ours, so it cannot share our environment: the
venv is made from the plain interpreter by the locked uv from ``requirements/ralph.lock``
(PyPI or uv's cache, at test time only; nothing of it is needed to run forceskill).
"""

from __future__ import annotations

import base64
import json
import signal
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tests.packaging.install import LOCK, base_python, clean_env, run
from tests.scaleout.servers import free_port

RALPH_LOCK = LOCK.parent / "ralph.lock"
# ralph 5.1.0's filesystem LRS writes with the data backend's default operation, CREATE, which
# refuses an existing file: it stores the first statement and answers 500 to every later one
# ("already exists and overwrite is not allowed"). The launcher makes that backend append (what
# it means to do), then serves ralph's app unchanged: its validation and PUT dedupe are ralph's.
LAUNCHER = """
import sys
import uvicorn
from ralph.backends.data.base import BaseOperationType
from ralph.backends.lrs.fs import FSLRSBackend
FSLRSBackend.default_operation_type = BaseOperationType.APPEND
uvicorn.run("ralph.api:app", host="127.0.0.1", port=int(sys.argv[1]), log_level="info")
"""
USERNAME, PASSWORD = "forceskill", "lrs-test-password"
HOME_PAGE = "http://forceskill.test/"


def install_ralph(venv: Path) -> Path:
    """A venv holding ralph's LRS at the lock's versions; returns its interpreter."""
    run([base_python(), "-m", "venv", "--without-pip", venv], env=clean_env())
    python = venv / "bin" / "python"
    run([sys.executable, "-m", "uv", "pip", "install", "-q", "--python", python, "-r", RALPH_LOCK],
        env=clean_env())  # fmt: skip
    return python


def _write_credentials(python: Path, path: Path) -> None:
    """ralph's basic-auth file: one user with every scope (bcrypt hash, made by ralph's bcrypt)."""
    script = (
        "import bcrypt, json, sys\n"
        "h = bcrypt.hashpw(sys.argv[2].encode(), bcrypt.gensalt()).decode()\n"
        "user = {'username': sys.argv[1], 'hash': h, 'scopes': ['all'],\n"
        "        'agent': {'account': {'name': sys.argv[1], 'homePage': sys.argv[3]}}}\n"
        "json.dump([user], open(sys.argv[4], 'w'))\n"
    )
    run([python, "-c", script, USERNAME, PASSWORD, HOME_PAGE, path], env=clean_env())


@dataclass
class Ralph:
    """One ralph LRS on ``port`` storing into ``folder`` (kept across stop and start)."""

    python: Path
    folder: Path
    port: int = field(default_factory=free_port)
    process: subprocess.Popen[bytes] | None = None

    @property
    def endpoint(self) -> str:
        """The xAPI base URL, as FORCESKILL_XAPI_ENDPOINT takes it."""
        return f"http://127.0.0.1:{self.port}/xAPI/"

    def start(self, timeout: float = 120.0) -> None:
        """Start the server and wait until its health route answers."""
        auth = self.folder / "auth.json"
        if not auth.exists():
            _write_credentials(self.python, auth)
        env = clean_env(
            RALPH_AUTH_FILE=str(auth),
            RALPH_RUNSERVER_BACKEND="fs",
            RALPH_BACKENDS__LRS__FS__DEFAULT_DIRECTORY_PATH=str(self.folder),
        )
        with (self.folder / "ralph.log").open("ab") as log:
            self.process = subprocess.Popen(
                [self.python, "-c", LAUNCHER, str(self.port)],
                cwd=self.folder, env=env, stdout=log, stderr=log,
            )  # fmt: skip
        deadline = time.monotonic() + timeout
        while not self._healthy():
            if time.monotonic() > deadline or self.process.poll() is not None:
                self.stop()
                raise AssertionError(f"ralph did not come up: see {self.folder / 'ralph.log'}")
            time.sleep(0.1)

    def _healthy(self) -> bool:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/__heartbeat__", timeout=2):
                return True
        except OSError:
            return False

    def stop(self) -> None:
        """Stop the server (the LRS is down until started again)."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=30)
        self.process = None

    def _get(self, query: str) -> Any:
        request = urllib.request.Request(
            f"{self.endpoint}statements?{query}",
            headers={
                "X-Experience-API-Version": "1.0.3",
                "Authorization": "Basic "
                + base64.b64encode(f"{USERNAME}:{PASSWORD}".encode()).decode(),
            },
        )
        with urllib.request.urlopen(request, timeout=10) as answer:
            return json.load(answer)

    def statements(self) -> list[dict[str, Any]]:
        """Every statement the LRS stored, following its ``more`` links."""
        found: list[dict[str, Any]] = []
        query = "limit=100"
        while True:
            page = self._get(query)
            found.extend(page["statements"])
            more = page.get("more")
            if not more:
                return found
            query = more.split("?", 1)[1]

    def validate(self, statements: list[dict[str, Any]]) -> None:
        """Check ``statements`` against ralph's strict xAPI 1.0.3 statement model (its PUT
        checks only a lax minimum: actor, verb and object ids)."""
        script = (
            "import json, sys\n"
            "from ralph.models.xapi.base.statements import BaseXapiStatement\n"
            "for statement in json.load(sys.stdin):\n"
            "    BaseXapiStatement.model_validate(statement)\n"
        )
        run([self.python, "-c", script], input=json.dumps(statements), env=clean_env())

    def with_id(self, statement_id: str) -> list[dict[str, Any]]:
        """The stored statements of ``statement_id`` (ralph answers a list: one when stored)."""
        return self._get(f"statementId={statement_id}")["statements"]
