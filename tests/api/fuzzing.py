"""One schemathesis run with every check (`--checks all`) against a live server, as the bounded
in-suite test and `scripts/schemathesis_nightly` run it, and its failures summarised.

The run is the schemathesis command line in a subprocess (the same engine, phases and checks a
person would run by hand), with `tests/api/schemathesis_hooks.py` keeping its own credential
alive, and an NDJSON report read back here: each failure once per (operation, check, title,
status), which is how the counts in the report compare from one run to the next.
"""

from __future__ import annotations

import collections
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# The two simulated robot experiments and the phantom report take tens of seconds per call; their
# own tests cover them (tests/api/test_robot.py, test_robot_phantom_report.py).
SLOW = r"/robot/(medium/experiments|studies/expert-sweep|phantom-report)$"
# Every check of schemathesis 4.32 (`--checks all`) but `max_response_time`, which `all` turns on
# with a 10 s limit: latency depends on the machine's load and is the benchmarks' to measure.
CHECKS = (
    "not_a_server_error",
    "status_code_conformance",
    "content_type_conformance",
    "response_headers_conformance",
    "response_schema_conformance",
    "negative_data_rejection",
    "positive_data_acceptance",
    "missing_required_header",
    "unsupported_method",
    "allow_header_conformance",
    "use_after_free",
    "ensure_resource_availability",
    "ignored_auth",
    "object_level_authorization",
)

# Schema-valid requests the service refuses by rules JSON Schema cannot state (two fields that
# go together, distinct masses, a list's own cursors, the common-password list): reported with
# their count, not a failure of the run.
REPORTED_ONLY = frozenset({"positive_data_acceptance"})


@dataclass(frozen=True)
class Failure:
    """One distinct failure: which operation, which check, what it said, which status."""

    operation: str
    check: str
    title: str
    status: int | None
    message: str


@dataclass(frozen=True)
class Credential:
    """The run's bearer token and the ids the hooks keep it from revoking or demoting."""

    token: str
    token_id: int
    user_id: int


def run(
    base_url: str,
    credential: Credential,
    report_dir: Path,
    bounds: list[str],
    spared: tuple[Credential, ...] = (),
) -> tuple[int, list[Failure]]:
    """Run schemathesis on `base_url` with every check; its exit code and distinct failures.

    `bounds` are the command line's limits (``--max-examples``, ``--max-time``, ``--phases``);
    the `spared` credentials (other runs') are kept alive as the run's own is.
    """
    kept = (credential, *spared)
    report = report_dir / "events.ndjson"
    command = [sys.executable, "-m", "schemathesis.cli", "run", f"{base_url}/openapi.json"]
    command += ["--checks", ",".join(CHECKS), "--mode", "all", "--exclude-path-regex", SLOW]
    command += ["-H", f"Authorization: Bearer {credential.token}"]
    command += ["--workers", "1", "--seed", "21", "--no-shrink", "--generation-database", "none"]
    # A generous timeout: on a loaded machine a heavy report can take longer than the default
    # 10 s, which would be a network error, not an answer the checks can judge.
    command += ["--request-timeout", "300"]
    command += ["--report", "ndjson", "--report-ndjson-path", str(report), "--no-color"]
    command += bounds
    env = os.environ | {
        "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
        "SCHEMATHESIS_HOOKS": "tests.api.schemathesis_hooks",
        "FORCESKILL_FUZZ_TOKEN_ID": ",".join(str(c.token_id) for c in kept),
        "FORCESKILL_FUZZ_USER_ID": ",".join(str(c.user_id) for c in kept),
    }
    with (report_dir / "output.txt").open("w") as output:
        done = subprocess.run(  # in the report folder, where it keeps its .schemathesis cache
            command, cwd=report_dir, env=env, stdout=output, stderr=subprocess.STDOUT, check=False
        )
    return done.returncode, failures(report)


def failures(report: Path) -> list[Failure]:
    """The distinct failed checks of an NDJSON report, in the order first seen."""
    seen: dict[tuple[str, str, str, int | None], Failure] = {}
    with report.open() as events:
        for line in events:
            event = json.loads(line)
            finished = event.get("ScenarioFinished")
            if finished is None or finished["status"] != "failure":
                continue
            recorder = finished["recorder"]
            for case_id, checks in recorder["checks"].items():
                response = (recorder["interactions"].get(case_id) or {}).get("response") or {}
                for check in checks:
                    if check["status"] != "failure":
                        continue
                    failure = check["failure_info"]["failure"]
                    found = Failure(
                        operation=failure.get("operation") or recorder["label"],
                        check=check["name"],
                        title=failure["title"],
                        status=response.get("status_code"),
                        message=failure.get("message", "")[:500],
                    )
                    seen.setdefault(
                        (found.operation, found.check, found.title, found.status), found
                    )
    return list(seen.values())


def errors(report: Path) -> list[str]:
    """The errors of an NDJSON report (a request that got no answer, a schema it could not
    generate for), each as "label: type: message"."""
    found = []
    with report.open() as events:
        for line in events:
            event = json.loads(line)
            error = event.get("NonFatalError") or event.get("FatalError")
            if error is not None:
                value = error.get("value", {})
                where = error.get("label", "run")
                found.append(f"{where}: {value.get('type')}: {value.get('message', '')[:300]}")
    return found


def counts(found: list[Failure]) -> dict[str, int]:
    """Distinct failures per check, most first."""
    return dict(collections.Counter(f.check for f in found).most_common())
