"""The live socket obeys the trial's feedback schedule: under ``none`` a trainee's socket gets no
force at all (no samples, no incision forces), while an instructor watching still gets them."""

from __future__ import annotations

import asyncio

from tests.api.test_live import SAME_ORIGIN, Site, ingest_token, login, reference_batches, site
from tests.event_loop import run_coroutine

from forceskill.services.ingest.live import LiveHub, without_force

__all__ = ["site"]  # the fixture, used by name


def test_a_withholding_subscription_sends_no_force_even_for_what_it_queued_before():
    async def scenario() -> list[dict]:
        hub = LiveHub()
        subscription = hub.subscribe(3)
        hub.publish_samples(3, [1, 2, 3], [0.0, 0.03, 0.06], [0.1, 2.5, 4.0])
        hub.publish(3, {"type": "incision", "index": 1, "side": "upper", "peak_n": 4.0,
                        "mean_n": 2.0, "profile_n": [0.1, 4.0], "duration_s": 1.2})  # fmt: skip
        hub.publish(3, {"type": "warning", "kind": "tare", "value": 2.5, "message": "m"})
        subscription.withhold_force = True  # decided after the messages were queued
        return [await asyncio.wait_for(subscription.get(), 5) for _ in range(3)]

    streaming, incision, warning = run_coroutine(scenario())
    assert isinstance(streaming.pop("server_time_s"), float)  # when the samples arrived (sync)
    assert streaming == {
        "type": "streaming",
        "trial_id": 3,
        "count": 3,
        "last_seq": 3,
        "dropped": 0,
    }
    assert incision == {"type": "incision", "index": 1, "side": "upper"}
    assert warning == {"type": "warning", "kind": "tare", "message": "m"}
    assert without_force({"type": "fitted", "trial_id": 3}) == {"type": "fitted", "trial_id": 3}


def _token(site: Site, email: str) -> str:
    headers = login(site, email)
    created = site.client.post(
        "/api/v1/tokens", json={"name": "watch", "scopes": ["read"]}, headers=headers
    )
    assert created.status_code == 201, created.text
    return created.json()["token"]


def test_under_none_the_trainee_socket_gets_no_force_and_the_instructor_does(site: Site):
    headers = login(site, site.world.instructor.email)
    schedule = f"/api/v1/progression/subjects/{site.world.subject.id}/schedule"
    assert site.client.put(schedule, json={"kind": "none"}, headers=headers).status_code == 200
    instructor = _token(site, site.world.instructor.email)
    bridge_token = ingest_token(site)  # leaves the trainee's browser session logged in
    created = site.client.post(
        "/api/v1/trials",
        json={"subject_id": site.world.subject.id},
        headers=login(site, site.world.trainee.email),
    )
    assert created.status_code == 201, created.text
    trial_id = created.json()["id"]
    batches, _ = reference_batches(site)
    path = f"/api/v1/live/trials/{trial_id}"
    watched = {"Authorization": f"Bearer {instructor}"}
    with (
        site.client.websocket_connect(path, headers=SAME_ORIGIN) as trainee_live,
        site.client.websocket_connect(path, headers=watched) as instructor_live,
    ):
        hellos = trainee_live.receive_json(), instructor_live.receive_json()
        assert [h["feedback"]["kind"] for h in hellos] == ["none", "none"]
        assert [h["feedback"]["withheld"] for h in hellos] == [True, False]
        with site.client.websocket_connect(
            "/api/v1/ingest/bridge", headers={"Authorization": f"Bearer {bridge_token}"}
        ) as bridge:
            for body in batches:
                bridge.send_json(body | {"trial_id": trial_id})
                assert bridge.receive_json()["type"] == "ack"
        received: dict[str, list[dict]] = {"trainee": [], "instructor": []}
        for name, socket in (("trainee", trainee_live), ("instructor", instructor_live)):
            while not received[name] or received[name][-1]["type"] != "trial_complete":
                received[name].append(socket.receive_json())
    trainee_types = {m["type"] for m in received["trainee"]}
    assert "samples" not in trainee_types and "streaming" in trainee_types
    assert not any("force_n" in m or "peak_n" in m for m in received["trainee"])
    trainee_incisions = [m for m in received["trainee"] if m["type"] == "incision"]
    assert [m["index"] for m in trainee_incisions] == list(range(1, 13))
    assert any(m["type"] == "samples" for m in received["instructor"])
    assert all(
        m["peak_n"] > 0 for m in received["instructor"] if m["type"] == "incision"
    )  # fmt: skip
