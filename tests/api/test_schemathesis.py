"""schemathesis with every check of `--checks all` (server errors, undocumented statuses,
response schemas and headers, invalid data accepted, unsupported methods and `Allow`, created
resources not found, use after free, ignored auth, ...; all but the 10 s response-time limit,
see `tests/api/fuzzing.py`) on every operation, tokens and users included, against a real
uvicorn, as the demo admin and as the demo trainee (issue 21 row 10).

It runs against its own migrated SQLite database holding the fitted reference cohort, built once
for the module, so every operation meets real data. The run is schemathesis' command line
(`tests/api/fuzzing.py`: positive and negative data, the coverage, fuzzing and stateful phases,
a fixed seed), bounded by examples per operation to about the cost of the run it replaced;
`scripts/schemathesis_nightly.py` runs the same for 5 minutes. The admin's run may revoke
tokens and change users, but not its own token or account (`tests/api/schemathesis_hooks.py`
sends those requests to a missing id), and the token is checked to still work afterwards.
"""

from __future__ import annotations

import json
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import select
from tests.api import fuzzing
from tests.scaleout.uvicorn_thread import serve

from forceskill.api.app import create_app
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.users import create_token
from forceskill.services.assessment.fitting import fit_unfitted
from forceskill.services.demo import ensure_demo
from forceskill.settings import Settings
from forceskill.storage.engine import transaction
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import User

ROLES = {"admin": "admin@forceskill.local", "trainee": "trainee@forceskill.local"}
# Examples per operation in the fuzzing phase; the coverage phase enumerates its own cases
# (every undeclared method, every kind of invalid value) whatever this bound.
BOUNDS = ["--max-examples", "3"]


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, dict]]:
    """A real uvicorn on the fuzzing database, and a credential per role."""
    url = f"sqlite:///{tmp_path_factory.mktemp('fuzz') / 'fuzz.db'}"
    upgrade(url)
    app = create_app(Settings(database_url=url, secret_key="fuzz-" + "k" * 40))
    credentials = {}
    with transaction(app.state.session_factory) as session:
        ensure_demo(session, reference_force_n=10.0)
        fit_unfitted(session)
        for role, email in ROLES.items():
            user = session.scalar(select(User).where(User.email == email))
            principal = Principal(user=user, scopes=ROLE_SCOPES[user.role], via="session")
            made = create_token(
                session, app.state.secret_key, principal, name=f"fuzz {role}",
                scopes=sorted(principal.scopes),
            )  # fmt: skip
            credentials[role] = fuzzing.Credential(made.token, made.row.id, user.id)
    with serve(app) as base_url:
        yield base_url, credentials
    app.state.engine.dispose()


def _me(base_url: str, token: str) -> int:
    request = urllib.request.Request(
        f"{base_url}/api/v1/auth/me", headers={"Authorization": f"Bearer {token}"}
    )
    with urllib.request.urlopen(request, timeout=60) as response:
        return int(json.loads(response.read())["id"])


@pytest.mark.timeout(900)  # every operation in one run: longer than the suite's 600 s per test
@pytest.mark.parametrize("role", list(ROLES))  # admin first: its run makes rows for the trainee's
def test_every_check_passes_on_every_operation(site, role: str, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    base_url, credentials = site
    credential = credentials[role]
    others = tuple(c for r, c in credentials.items() if r != role)
    code, found = fuzzing.run(base_url, credential, tmp_path, BOUNDS, spared=others)
    failed = [f for f in found if f.check not in fuzzing.REPORTED_ONLY]
    assert not failed, "\n".join(
        f"{f.check} {f.operation} [{f.status}] {f.title}: {f.message}" for f in failed
    )
    assert fuzzing.errors(tmp_path / "events.ndjson") == []
    output = (tmp_path / "output.txt").read_text()
    assert "Test cases:" in output, output[-3000:]
    assert code in (0, 1), output[-3000:]  # 1: only the reported-only failures
    assert _me(base_url, credential.token) == credential.user_id  # the run's token survived
