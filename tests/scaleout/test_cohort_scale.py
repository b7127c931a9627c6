"""Cohorts of 10,000 trials (issue 13 item 5): cohort analytics and figures cost a constant
number of queries, big planes are drawn as densities, and 50 concurrent clients get no error
while a 10,000-trial cohort report computes, on SQLite and on PostgreSQL."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from sqlalchemy import Engine, event
from sqlalchemy.orm import Session
from tests import factories
from tests.scaleout.servers import postgres_database
from tests.scaleout.uvicorn_thread import serve
from tests.synthetic_cohort import add_synthetic_cohort

from forceskill.api.app import create_app
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.users import create_token
from forceskill.settings import Settings
from forceskill.storage.engine import transaction
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import Subject, SubjectRole, UserRole
from forceskill.views import cohort as cohort_views

SECRET = "cohort-scale-test-secret-" + "x" * 32
CLIENTS = 50
BIG_COHORT = 10_000
MAX_ROUNDS = 3  # rounds a client makes at most (it stops earlier once the report is back)


@contextmanager
def counted_statements(engine: Engine) -> Iterator[list[str]]:
    """Every SQL statement the engine runs inside the block."""
    statements: list[str] = []

    def count(_conn, _cursor, statement, _params, _context, _many) -> None:  # type: ignore[no-untyped-def]
        statements.append(statement)

    event.listen(engine, "before_cursor_execute", count)
    try:
        yield statements
    finally:
        event.remove(engine, "before_cursor_execute", count)


def test_cohort_analytics_and_figures_run_as_many_queries_for_500_trials_as_for_50(
    session: Session, engine: Engine, as_admin: Any
) -> None:
    cohorts = {
        n: add_synthetic_cohort(session, n, name=f"Cohort of {n}", seed=n) for n in (50, 500)
    }
    session.commit()
    counts: dict[tuple[str, int], int] = {}
    for n, cohort in cohorts.items():
        for kind in ("figures/cohort", "analytics/cohort"):
            path = f"/api/v1/{kind}?cohort_id={cohort.cohort_id}"
            assert as_admin.get(path).status_code == 200  # warm: caches fill on the first call
            with counted_statements(engine) as statements:
                response = as_admin.get(path)
            assert response.status_code == 200, response.text
            body = response.json()
            assert body.get("n_trials", len(body.get("points", []))) == n
            assert body["skipped"] == []
            counts[(kind, n)] = len(statements)
    assert counts[("figures/cohort", 50)] == counts[("figures/cohort", 500)], counts
    assert counts[("analytics/cohort", 50)] == counts[("analytics/cohort", 500)], counts


def _plane_points(n: int, seed: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    return [
        {
            "label": f"T{i}",
            "role": "surgeon" if i % 7 == 0 else "student",
            "scores": {"A": float(rng.integers(0, 4))},
            "coordinates": {"pc1": float(rng.normal()), "pc2": float(rng.normal())},
        }
        for i in range(n)
    ]


def test_a_plane_past_a_few_thousand_trials_is_drawn_as_densities_of_one_size() -> None:
    few = cohort_views.DENSITY_ABOVE
    sizes = {}
    for n in (few + 1, 4 * few):
        figure = cohort_views.plane_figure(
            _plane_points(n, n), "pc1", "pc2", title="t", x_title="PC1 (sd)", y_title="PC2 (sd)"
        )
        assert not [t for t in figure["data"] if t.get("meta") == "trials"]  # no marker per trial
        densities = [t for t in figure["data"] if t.get("meta") == "trial-density"]
        assert {t["name"].split(" ")[0] for t in densities} == {"student", "surgeon"}
        assert all(np.nansum(np.array(t["z"], dtype=float)) > 0 for t in densities)
        assert sum(np.nansum(np.array(t["z"], dtype=float)) for t in densities) == n
        assert "density" in figure["layout"]["title"]["text"]
        sizes[n] = sum(len(t["z"]) * len(t["z"][0]) for t in figure["data"])
    assert sizes[few + 1] == sizes[4 * few]  # the figure does not grow with the cohort
    small = cohort_views.plane_figure(
        _plane_points(20, 0), "pc1", "pc2", title="t", x_title="PC1 (sd)", y_title="PC2 (sd)"
    )
    labels = [c for t in small["data"] if t.get("meta") == "trials" for c in t["customdata"]]
    assert len(labels) == 20 and "density" not in small["layout"]["title"]["text"]


@dataclass
class Outcome:
    """What the clients saw: every status (or exception) and when each request ended."""

    failures: list[str] = field(default_factory=list)
    ended: list[float] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def note(self, what: str, response: httpx.Response | None, error: Exception | None) -> None:
        with self.lock:
            self.ended.append(time.monotonic())
            if error is not None:
                self.failures.append(f"{what}: {type(error).__name__} {error}")
            elif response is not None and response.is_error:
                self.failures.append(f"{what}: {response.status_code} {response.text[:200]}")


@dataclass(frozen=True)
class BigSite:
    """A database with a 10,000-trial fitted cohort, one subject and one token per client."""

    app: Any
    admin_token: str
    cohort_id: int
    trial_ids: list[int]
    clients: list[tuple[str, int]]  # (token, subject id)


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def big_site(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[BigSite]:
    with _database(request.param, tmp_path) as url:
        upgrade(url)
        app = create_app(Settings(database_url=url, secret_key=SECRET))
        with transaction(app.state.session_factory) as session:
            world = factories.build_world(session)
            admin = Principal(world.admin, ROLE_SCOPES[UserRole.ADMIN], "session")
            big = add_synthetic_cohort(session, BIG_COHORT, name="Ten thousand")
            clients = []
            for i in range(CLIENTS):
                subject = Subject(
                    code=f"W{i:02d}", cohort_id=world.cohort.id, role=SubjectRole.STUDENT
                )
                session.add(subject)
                session.flush()
                token = create_token(session, SECRET, admin, name=f"c{i}", scopes=["read", "write"])
                clients.append((token.token, subject.id))
            report = create_token(session, SECRET, admin, name="report", scopes=["read"]).token
        try:
            yield BigSite(app, report, big.cohort_id, big.trial_ids, clients)
        finally:
            app.state.engine.dispose()


@contextmanager
def _database(kind: str, folder: Path) -> Iterator[str]:
    if kind == "sqlite":
        yield f"sqlite:///{folder / 'big.db'}"
    else:
        with postgres_database() as url:
            yield url


def _client(base: str, site: BigSite, number: int, done: threading.Event, seen: Outcome) -> None:
    """Reads and writes through the API until the report is back (at most MAX_ROUNDS rounds)."""
    token, subject_id = site.clients[number]
    trial_id = site.trial_ids[number * (len(site.trial_ids) // CLIENTS)]
    calls = [
        ("GET", "/api/v1/health", None),
        ("GET", f"/api/v1/trials?subject_id={subject_id}&page_size=5", None),
        ("POST", "/api/v1/trials", {"subject_id": subject_id}),
        ("GET", f"/api/v1/trials/{trial_id}/fit", None),
    ]
    report = ("GET", f"/api/v1/figures/trials/{trial_id}", None)  # the costly read: once
    headers = {"Authorization": f"Bearer {token}"}
    # a connection per request: a kept-alive one that the server closes after its 5 s idle
    # timeout just as the next request goes out is reset, whatever the application does
    # (HTTP's own race; a fresh run under load once saw "Connection reset by peer" here)
    fresh = httpx.Limits(max_keepalive_connections=0)
    with httpx.Client(base_url=base, timeout=600, headers=headers, limits=fresh) as client:
        for round_ in range(MAX_ROUNDS):
            for method, path, body in [*calls, report] if round_ == 0 else calls:
                response, error = None, None
                try:
                    response = client.request(method, path, json=body)
                except httpx.HTTPError as exc:
                    error = exc
                seen.note(f"client {number} {method} {path}", response, error)
            if done.is_set():
                break


def test_fifty_clients_get_no_error_while_a_10000_trial_cohort_report_computes(
    big_site: BigSite,
) -> None:
    seen = Outcome()
    done = threading.Event()
    answer: dict[str, Any] = {}
    with serve(big_site.app) as base:

        def report() -> None:
            with httpx.Client(base_url=base, timeout=1800) as client:
                answer["response"] = client.get(
                    f"/api/v1/figures/cohort?cohort_id={big_site.cohort_id}",
                    headers={"Authorization": f"Bearer {big_site.admin_token}"},
                )
                answer["ended"] = time.monotonic()
            done.set()

        threads = [threading.Thread(target=report)] + [
            threading.Thread(target=_client, args=(base, big_site, i, done, seen))
            for i in range(CLIENTS)
        ]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    response = answer["response"]
    assert response.status_code == 200, response.text[:500]
    assert response.json()["n_trials"] == BIG_COHORT
    assert "density" in response.json()["figures"]["pc12_plane"]["layout"]["title"]["text"]
    assert seen.failures == []
    assert min(seen.ended) < answer["ended"]  # clients were served while the report computed


def test_trial_lists_page_by_keyset_each_trial_once_in_order(
    session: Session, as_admin: Any
) -> None:
    cohort = add_synthetic_cohort(session, 120, name="Paged", seed=3)
    session.commit()
    url = f"/api/v1/trials?cohort_id={cohort.cohort_id}&page_size=50"
    first = as_admin.get(url).json()
    assert first["total"] == 120 and first["next_after"]
    seen, page = [], first
    while True:
        seen += [(t["performed_on"], t["id"]) for t in page["items"]]
        if page["next_after"] is None:
            break
        page = as_admin.get(f"{url}&after={page['next_after']}").json()
    assert len(seen) == 120 and seen == sorted(seen)
    assert {trial_id for _, trial_id in seen} == set(cohort.trial_ids)
    numbered = as_admin.get(f"{url}&page=2").json()["items"]  # numbered pages still work
    assert [t["id"] for t in numbered] == [trial_id for _, trial_id in seen[50:100]]
    refused = as_admin.get(f"{url}&after=not-a-cursor")
    assert refused.status_code == 422 and "cursor" in refused.json()["error"]["message"]
