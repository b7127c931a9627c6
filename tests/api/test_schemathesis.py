"""A bounded schemathesis run over the OpenAPI spec: no generated request makes the server fail."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from tests.conftest import login_client

from forceskill.services.reference_cohort import import_reference


@pytest.fixture
def api_schema(app, world, session):  # type: ignore[no-untyped-def]
    import_reference(session, None, reference_force_n=10.0)
    session.commit()
    admin = login_client(app, world.admin.email)
    token = admin.post(
        "/api/v1/tokens", json={"name": "fuzz", "scopes": ["read", "write", "ingest", "robot"]}
    ).json()["token"]
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    schema.config.headers = {"Authorization": f"Bearer {token}"}
    return schema


schema = schemathesis.pytest.from_fixture("api_schema")


@schema.parametrize()
@settings(
    max_examples=15,
    deadline=None,
    derandomize=True,
    suppress_health_check=list(HealthCheck),
)
def test_no_server_errors(case):  # type: ignore[no-untyped-def]
    response = case.call()
    assert response.status_code < 500, f"{case.method} {case.formatted_path}: {response.text}"
