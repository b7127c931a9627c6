"""Live push: the per-trial hub (bounded queues, display rate, decimation) and the WebSocket."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from starlette.websockets import WebSocketDisconnect
from tests import factories
from tests.databases import new_migrated_sqlite
from tests.event_loop import run_coroutine

from forceskill.api.app import create_app
from forceskill.reference_data import load_trials
from forceskill.services.ingest.live import LiveHub, LiveSettingsError
from forceskill.settings import Settings
from forceskill.storage.models import ApiToken

pytestmark = pytest.mark.timeout(120)


# -- the hub ---------------------------------------------------------------------------------


def test_a_stalled_subscriber_stays_bounded_and_others_get_everything() -> None:
    async def scenario() -> tuple[int, int, int, list[int], list[int]]:
        hub = LiveHub(queue_size=8)
        stalled = hub.subscribe(1)
        reader = hub.subscribe(1)
        received: list[int] = []

        async def read() -> None:
            while len(received) < 1000:
                received.append((await reader.get())["n"])

        task = asyncio.create_task(read())
        for n in range(1000):
            hub.publish(1, {"type": "incision", "n": n})
            await asyncio.sleep(0)
        await asyncio.wait_for(task, 10)
        kept = [stalled.queue.get_nowait()["n"] for _ in range(stalled.queue.qsize())]
        return stalled.queue.maxsize, stalled.dropped, reader.dropped, kept, received

    maxsize, dropped, reader_dropped, kept, received = run_coroutine(scenario())
    assert received == list(range(1000)) and reader_dropped == 0
    assert len(kept) == maxsize == 8 and dropped == 992
    assert kept == list(range(992, 1000))  # the oldest were dropped


def test_samples_go_out_at_display_rate_with_the_samples_since_the_last_message() -> None:
    async def scenario() -> tuple[list[dict], float]:
        hub = LiveHub(message_rate_hz=30.0, max_samples_per_message=1000)
        sub = hub.subscribe(7)
        start = time.monotonic()
        for k in range(300):  # 300 samples as fast as possible, in 30 pieces
            seq = list(range(10 * k, 10 * k + 10))
            hub.publish_samples(7, seq, [s / 1000 for s in seq], [0.5] * 10)
            await asyncio.sleep(0.001)
        await asyncio.sleep(0.1)  # let the last coalesced message out
        elapsed = time.monotonic() - start
        messages = [sub.queue.get_nowait() for _ in range(sub.queue.qsize())]
        return messages, elapsed

    messages, elapsed = run_coroutine(scenario())
    assert len(messages) <= 3 + elapsed * 30.0  # a burst of 3, then 30 a second
    assert [s for m in messages for s in m["seq"]] == list(range(3000))
    assert all(m["type"] == "samples" and m["stride"] == 1 for m in messages)


def test_samples_and_events_from_an_ingest_thread_arrive_in_order() -> None:
    async def scenario() -> list[dict]:
        hub = LiveHub(queue_size=1024, message_rate_hz=1000.0, max_samples_per_message=10_000)
        sub = hub.subscribe(5)

        def ingest() -> None:  # a reader thread: 500 chunks, an event after every 100th
            for k in range(500):
                hub.publish_samples(5, [k], [k / 1000], [0.0])
                if k % 100 == 99:
                    hub.publish(5, {"type": "warning", "after": k})

        worker = threading.Thread(target=ingest)
        worker.start()
        await asyncio.to_thread(worker.join)
        received: list[dict] = []
        while sum(len(m.get("seq", ())) for m in received) < 500 or len(received) < 6:
            received.append(await asyncio.wait_for(sub.get(), 10))
        return received

    received = run_coroutine(scenario())
    seen = -1
    for message in received:
        if message["type"] == "samples":
            assert message["seq"][0] == seen + 1
            seen = message["seq"][-1]
        else:
            assert message["after"] == seen  # after exactly the samples that preceded it
    assert seen == 499


def test_a_message_with_too_many_samples_is_decimated_keeping_the_newest() -> None:
    async def scenario() -> dict:
        hub = LiveHub(max_samples_per_message=100)
        sub = hub.subscribe(3)
        seq = list(range(1000))
        hub.publish_samples(3, seq, [s / 1000 for s in seq], [float(s) for s in seq])
        return await sub.get()

    message = run_coroutine(scenario())
    assert message["stride"] == 10 and len(message["seq"]) == 100
    assert message["seq"][-1] == 999 and message["force_n"][-1] == 999.0
    assert np.all(np.diff(message["seq"]) == 10)


def test_hub_settings_are_checked() -> None:
    with pytest.raises(LiveSettingsError):
        LiveHub(queue_size=0)
    with pytest.raises(LiveSettingsError):
        LiveHub(message_rate_hz=0)


# -- the WebSocket ---------------------------------------------------------------------------


@dataclass
class Site:
    client: TestClient
    world: factories.World
    trial_id: int


@pytest.fixture
def site(tmp_path: Path) -> Iterator[Site]:
    url = f"sqlite:///{tmp_path / 'live.db'}"
    new_migrated_sqlite(url)
    app = create_app(Settings(database_url=url, secret_key="k" * 48))
    with app.state.session_factory() as session:
        world = factories.build_world(session)
        trial = factories.recording_trial(session, world.subject.id)
        session.commit()
    with TestClient(app, raise_server_exceptions=False) as client:
        yield Site(client, world, trial.id)
    app.state.engine.dispose()


def login(site: Site, email: str) -> dict[str, str]:
    response = site.client.post(
        "/api/v1/auth/login", json={"email": email, "password": factories.PASSWORD}
    )
    assert response.status_code == 200, response.text
    return {"X-CSRF-Token": response.json()["csrf_token"]}


def ingest_token(site: Site) -> str:
    headers = login(site, site.world.trainee.email)
    created = site.client.post(
        "/api/v1/tokens", json={"name": "bridge", "scopes": ["ingest", "read"]}, headers=headers
    )
    return created.json()["token"]


def reference_batches(site: Site, size: int = 250) -> tuple[list[dict], np.ndarray]:
    """Bridge batches replaying reference trial B at 4 N (rest between cuts), and its peaks."""
    profiles = next(t for t in load_trials() if t.label == "B").profiles * 4.0
    force = np.concatenate([np.zeros(100)] + [np.r_[p, np.zeros(100)] for p in profiles])
    noise = np.random.default_rng(1).normal(0, 8, force.size)
    counts = 10_000_000 + np.rint(force * 3752.0 + noise).astype(int)
    rows = [[k, k * 33_333, int(c), 5_000_000, 0] for k, c in enumerate(counts)]
    batches = [
        {
            "stream_id": "bridge-live",
            "trial_id": site.trial_id,
            "first_seq": k,
            "samples": rows[k : k + size],
        }
        for k in range(0, len(rows), size)
    ]
    return batches, profiles.max(axis=1)


SAME_ORIGIN = {"Origin": "http://testserver"}


def test_a_browser_sees_samples_incisions_and_completion_live(site: Site) -> None:
    token = ingest_token(site)
    login(site, site.world.trainee.email)  # the browser: session cookie
    batches, peaks = reference_batches(site)
    with site.client.websocket_connect(
        f"/api/v1/live/trials/{site.trial_id}", headers=SAME_ORIGIN
    ) as live:
        hello = live.receive_json()
        assert hello["type"] == "hello" and hello["status"] == "recording"
        assert hello["incisions"] == []
        with site.client.websocket_connect(
            "/api/v1/ingest/bridge", headers={"Authorization": f"Bearer {token}"}
        ) as bridge:
            for body in batches:
                bridge.send_json(body)
                assert bridge.receive_json()["type"] == "ack"
        messages = []
        while not messages or messages[-1]["type"] != "trial_complete":
            messages.append(live.receive_json())
    incisions = [m for m in messages if m["type"] == "incision"]
    assert [m["index"] for m in incisions] == list(range(1, 13))
    assert [m["side"] for m in incisions[:2]] == ["upper", "lower"]
    # peak over the cut: the replayed peak, within noise and the baseline followed in cuts
    np.testing.assert_allclose([m["peak_n"] for m in incisions], peaks, atol=0.06)
    assert all(0 < m["mean_n"] < m["peak_n"] for m in incisions)
    for m in incisions:  # the whole cut, decimated, with its duration
        assert 2 <= len(m["profile_n"]) <= 400 and m["duration_s"] > 0
        assert max(m["profile_n"]) == pytest.approx(m["peak_n"], abs=0.06)
    samples = [s for m in messages if m["type"] == "samples" for s in m["seq"]]
    assert samples == sorted(samples) and samples[-1] > 3000
    assert messages[-1] == {"type": "trial_complete", "incisions": 12, "trial_id": site.trial_id}


def test_a_socket_opened_with_a_token_records_its_use(site: Site) -> None:
    token = ingest_token(site)  # created with the session cookie: never used yet

    def last_used() -> object:
        with site.client.app.state.session_factory() as session:
            return session.scalar(select(ApiToken.last_used_at))

    assert last_used() is None
    bearer = {"Authorization": f"Bearer {token}"}
    with site.client.websocket_connect(
        f"/api/v1/live/trials/{site.trial_id}", headers=bearer
    ) as live:
        assert live.receive_json()["type"] == "hello"
        assert last_used() is not None  # recorded when the socket opened, before its hello


def test_live_sockets_need_a_login_that_may_see_the_trial(site: Site) -> None:
    path = f"/api/v1/live/trials/{site.trial_id}"
    with site.client.websocket_connect(path) as socket:
        assert socket.receive_json()["code"] == "not_authenticated"
        with pytest.raises(WebSocketDisconnect) as closed:
            socket.receive_json()
        assert closed.value.code == 4401
    login(site, site.world.other_trainee.email)
    with site.client.websocket_connect(path, headers=SAME_ORIGIN) as socket:
        # Another subject's trial answers as a missing one (issue 10 finding 16).
        assert socket.receive_json()["code"] == "not_found"
    login(site, site.world.trainee.email)
    with site.client.websocket_connect(path, headers={"Origin": "http://evil.example"}) as socket:
        assert "same-origin" in socket.receive_json()["message"]
    site.client.cookies.clear()
    token = ingest_token(site)
    site.client.cookies.clear()
    bearer = {"Authorization": f"Bearer {token}"}
    with site.client.websocket_connect(path, headers=bearer) as socket:
        hello = socket.receive_json()
    assert hello["type"] == "hello" and hello["force_alarm_n"] is None
    band = hello["target_band_n"]
    assert 0 < band["low"] < band["high"] and "surgeons" in band["source"]
    assert hello["instrument"] is None and hello["calibration"] is None
