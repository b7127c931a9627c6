"""REST of recording trials a station finds again: the list with the running session and who
started it, and the discard that stops it and deletes what it recorded (refusals change
nothing). On a real SQLite file: ingest threads write to it."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from tests import factories
from tests.databases import new_migrated_sqlite

from forceskill.api.app import create_app
from forceskill.settings import Settings

pytestmark = pytest.mark.timeout(120)

RECORDINGS = "/api/v1/ingest/recordings"


@dataclass
class Site:
    client: TestClient
    world: factories.World
    trial_id: int


@pytest.fixture
def site(tmp_path: Path) -> Iterator[Site]:
    url = f"sqlite:///{tmp_path / 'site.db'}"
    new_migrated_sqlite(url)
    app = create_app(Settings(database_url=url, secret_key="k" * 48))
    with app.state.session_factory() as session:
        world = factories.build_world(session)
        trial = factories.recording_trial(session, world.subject.id, "S01-live")
        session.commit()
    with TestClient(app, raise_server_exceptions=False) as client:
        yield Site(client, world, trial.id)
    app.state.engine.dispose()


def login(site: Site, email: str) -> dict[str, str]:
    site.client.cookies.clear()
    response = site.client.post(
        "/api/v1/auth/login", json={"email": email, "password": factories.PASSWORD}
    )
    assert response.status_code == 200, response.text
    return {"X-CSRF-Token": response.json()["csrf_token"]}


def test_a_recording_is_listed_to_its_station_and_discarded_only_as_confirmed(site) -> None:
    headers = login(site, site.world.trainee.email)
    assert site.client.get(RECORDINGS).json() == []
    started = site.client.post(
        "/api/v1/ingest/sessions",
        json={"trial_id": site.trial_id, "port": "emulator"},
        headers=headers,
    )
    assert started.status_code == 201, started.text
    (row,) = site.client.get(RECORDINGS).json()
    assert row["trial_id"] == site.trial_id and row["session_id"] == started.json()["id"]
    assert row["live"] and row["started_by_you"] and row["state"] == "running"
    assert row["incisions"] == 0 and row["ended_reason"] is None

    discard = f"{RECORDINGS}/{site.trial_id}/discard"
    wrong = site.client.post(discard, json={"incisions": 2}, headers=headers)
    assert wrong.status_code == 409 and wrong.json()["error"]["details"] == {"incisions": 0}
    for body in ({"incisions": "0"}, {"incisions": -1}, {"incisions": 101}, {}):
        assert site.client.post(discard, json=body, headers=headers).status_code == 422
    assert site.client.get(RECORDINGS).json()[0]["live"]  # refused: still recording

    # another trainee neither sees it nor may discard it (404, as a missing trial)
    other = login(site, site.world.other_trainee.email)
    assert site.client.get(RECORDINGS).json() == []
    refused = site.client.post(discard, json={"incisions": 0}, headers=other)
    assert refused.status_code == 404
    # the instructor of its cohort sees it, not as theirs
    login(site, site.world.instructor.email)
    (seen,) = site.client.get(RECORDINGS).json()
    assert seen["trial_id"] == site.trial_id and not seen["started_by_you"]

    headers = login(site, site.world.trainee.email)
    done = site.client.post(discard, json={"incisions": 0}, headers=headers)
    assert done.status_code == 204, done.text
    assert site.client.get(f"/api/v1/trials/{site.trial_id}").status_code == 404
    assert site.client.get(RECORDINGS).json() == []
    again = site.client.post(discard, json={"incisions": 0}, headers=headers)
    assert again.status_code == 404
    # its emulator ended: the account may start another one
    trial = site.client.post(
        "/api/v1/trials", json={"subject_id": site.world.subject.id}, headers=headers
    ).json()
    deadline = time.monotonic() + 30
    while True:
        second = site.client.post(
            "/api/v1/ingest/sessions",
            json={"trial_id": trial["id"], "port": "emulator"},
            headers=headers,
        )
        if second.status_code != 409 or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    assert second.status_code == 201, second.text
    site.client.post(f"/api/v1/ingest/sessions/{second.json()['id']}/stop", headers=headers)
