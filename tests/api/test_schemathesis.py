"""A bounded schemathesis run over the OpenAPI spec, as the demo instructor and the demo trainee:
no generated request, alone or in a linked sequence, gets a 5xx or a response that violates the
response schema.

It runs against its own migrated SQLite database holding the fitted reference cohort, built once
for the module, so every operation meets real data (the per-test rollback fixtures would refit
the cohort for each operation). The stateful part follows the links schemathesis infers from the
spec (a created resource's id feeds the operations on it), since the spec declares none itself.
Everything is derandomised and bounded by max_examples and the number of steps.
"""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from schemathesis.checks import not_a_server_error
from schemathesis.core.failures import FailureGroup
from schemathesis.specs.openapi.checks import response_schema_conformance
from sqlalchemy import select

from forceskill.api.app import create_app
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.users import create_token
from forceskill.services.assessment.fitting import fit_unfitted
from forceskill.services.demo import ensure_demo
from forceskill.settings import Settings
from forceskill.storage.engine import transaction
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import User

ROLES = {"instructor": "instructor@forceskill.local", "trainee": "trainee@forceskill.local"}
CHECKS = [not_a_server_error, response_schema_conformance]
# The two simulated robot experiments and the phantom report take tens of seconds per call; their
# own tests cover them (tests/api/test_robot.py, test_robot_phantom_report.py), and every other
# operation is fuzzed here.
SLOW = r"/robot/(medium/experiments|studies/expert-sweep|phantom-report)$"
# No shrinking: a failure is reported as found, which keeps a failing run as short as a passing one.
BOUNDED = {
    "phases": [Phase.explicit, Phase.generate],
    "deadline": None,
    "derandomize": True,
    "database": None,
    "suppress_health_check": list(HealthCheck),
}


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory):  # type: ignore[no-untyped-def]
    """The app's schema (bound to the app) and a bearer token per role."""
    url = f"sqlite:///{tmp_path_factory.mktemp('fuzz') / 'fuzz.db'}"
    upgrade(url)
    app = create_app(Settings(database_url=url, secret_key="fuzz-" + "k" * 40))
    tokens = {}
    with transaction(app.state.session_factory) as session:
        ensure_demo(session, reference_force_n=10.0)
        fit_unfitted(session)
        for role, email in ROLES.items():
            user = session.scalar(select(User).where(User.email == email))
            principal = Principal(user=user, scopes=ROLE_SCOPES[user.role], via="session")
            scopes = sorted(principal.scopes)
            tokens[role] = create_token(
                session, app.state.secret_key, principal, name=f"fuzz {role}", scopes=scopes
            ).token
    # Loaded from the app object, not over ASGI: building the spec can take longer than the
    # loader's 10 s read timeout on a busy machine.
    schema = schemathesis.openapi.from_dict(app.openapi()).exclude(path_regex=SLOW)
    schema.app = app
    yield schema, tokens
    app.state.engine.dispose()


@pytest.mark.timeout(900)  # one test for every operation: longer than the suite's 600 s per test
def test_no_server_errors_or_schema_violations(fuzzed):  # type: ignore[no-untyped-def]
    """Every operation, each generated request sent once per role; all failures reported.

    The operations are walked here rather than through schemathesis' pytest plugin, whose
    fixture-loaded schemas break on pytest 9.2 ('Function' object has no attribute '_nodeid').
    """
    api, tokens = fuzzed
    failures = {}
    for result in api.get_all_operations():
        operation = result.ok()

        @given(case=operation.as_strategy())
        @settings(max_examples=6, **BOUNDED)
        def send(case):  # type: ignore[no-untyped-def]
            for token in tokens.values():
                case.call_and_validate(headers={"Authorization": f"Bearer {token}"}, checks=CHECKS)

        try:
            send()
        except (Exception, FailureGroup) as exc:  # every operation's failures are collected
            failures[operation.label] = str(exc)[:2000]
    assert not failures, "\n\n".join(f"{label}: {text}" for label, text in failures.items())


@pytest.mark.parametrize("role", sorted(ROLES))
def test_linked_sequences_keep_to_the_schema(fuzzed, role):  # type: ignore[no-untyped-def]
    api, tokens = fuzzed
    headers = {"Authorization": f"Bearer {tokens[role]}"}

    class Workflow(api.as_state_machine()):  # type: ignore[misc]
        def get_call_kwargs(self, case):  # type: ignore[no-untyped-def]
            return {"headers": headers}

        def validate_response(self, response, case, additional_checks=None, **kwargs):  # type: ignore[no-untyped-def]
            case.validate_response(response, checks=CHECKS)

    assert api.statistic.transitions.total > 100, "schemathesis inferred (almost) no links"
    Workflow.run(settings=settings(max_examples=12, stateful_step_count=6, **BOUNDED))
