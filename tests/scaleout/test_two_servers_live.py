"""Two real `forceskill serve` processes on one PostgreSQL database and one Redis prefix: a
bridge streams to process A while live clients (a WebSocket client, and chromium on the live
page) watch on B (and on A), and failed logins on either process count together."""

from __future__ import annotations

import json
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
import redis
from tests import factories
from tests.scaleout.live_browser import browser_login, open_live_page
from tests.scaleout.servers import (
    ServerProcess,
    Site,
    bearer,
    broker_env,
    postgres_database,
    redis_prefix,
    running,
    seed_site,
)
from websockets.sync.client import ClientConnection, connect

from forceskill.reference_data import load_trials
from forceskill.services.broker.live import encode_envelope, live_channel
from forceskill.services.broker.login_limiter import RedisLoginBackoff, key_digest
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.models import Trial

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(600)]

FREE_FAILURES = 4


@dataclass
class TwoServers:
    """Both processes, the seeded site and the Redis prefix they share."""

    site: Site
    a: ServerProcess
    b: ServerProcess
    redis: redis.Redis
    prefix: str


@pytest.fixture(scope="module")
def two(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TwoServers]:
    """Processes A and B on one fresh database and one Redis prefix, for the module."""
    folder = tmp_path_factory.mktemp("two-servers")
    with redis_prefix() as (client, prefix), postgres_database() as url:
        site = seed_site(url)
        env = broker_env(prefix, url, FORCESKILL_LOGIN_ATTEMPTS_PER_MINUTE=str(FREE_FAILURES))
        a = ServerProcess(folder / "a.log", env)
        b = ServerProcess(folder / "b.log", env)
        with running([a, b]):
            yield TwoServers(site, a, b, client, prefix)


def receive(socket: ClientConnection, deadline: float) -> dict:
    """The next JSON message, waiting at most until ``deadline`` (monotonic)."""
    return json.loads(socket.recv(timeout=max(0.1, deadline - time.monotonic())))


def until(socket: ClientConnection, kind: str, timeout: float = 180.0) -> list[dict]:
    """Messages up to and including the first of type ``kind``."""
    deadline = time.monotonic() + timeout
    messages = [receive(socket, deadline)]
    while messages[-1]["type"] != kind:
        messages.append(receive(socket, deadline))
    return messages


def reference_batches(trial_id: int, stream_id: str = "two-servers", size: int = 250) -> list[dict]:
    """Bridge batches replaying reference trial B at 4 N with rests between cuts."""
    profiles = next(t for t in load_trials() if t.label == "B").profiles * 4.0
    force = np.concatenate([np.zeros(100)] + [np.r_[p, np.zeros(100)] for p in profiles])
    noise = np.random.default_rng(1).normal(0, 8, force.size)
    counts = 10_000_000 + np.rint(force * 3752.0 + noise).astype(int)
    rows = [[k, k * 33_333, int(c), 5_000_000, 0] for k, c in enumerate(counts)]
    return [
        {
            "stream_id": stream_id,
            "trial_id": trial_id,
            "first_seq": k,
            "samples": rows[k : k + size],
        }
        for k in range(0, len(rows), size)
    ]


def both_listening(two: TwoServers, sockets: list[ClientConnection]) -> None:
    """Publish probes as a third process would, until every live socket has received one:
    then both servers' subscribers are reading the trial's channel."""
    channel = live_channel(two.prefix, two.site.trial_id)
    waiting = list(sockets)
    deadline = time.monotonic() + 120
    n = 0
    while waiting:
        assert time.monotonic() < deadline, "a server's subscriber never delivered the probe"
        n += 1
        probe = encode_envelope("probe", n, two.site.trial_id, {"event": {"type": "probe"}})
        two.redis.publish(channel, probe)
        for socket in list(waiting):
            try:
                message = json.loads(socket.recv(timeout=1.0))
            except TimeoutError:
                continue
            assert message["type"] == "probe", message
            waiting.remove(socket)
    for socket in sockets:  # the probes published before a socket's first one arrived
        while True:
            try:
                assert json.loads(socket.recv(timeout=1.0))["type"] == "probe"
            except TimeoutError:
                break


def test_a_live_client_on_b_sees_the_samples_bridged_to_a_in_order_once(two: TwoServers) -> None:
    trial = two.site.trial_id
    path = f"/api/v1/live/trials/{trial}"
    batches = reference_batches(trial)
    last_seq = batches[-1]["first_seq"] + len(batches[-1]["samples"]) - 1
    headers = bearer(two.site.token)
    with (
        connect(two.b.ws(path), additional_headers=headers) as on_b,
        connect(two.a.ws(path), additional_headers=headers) as on_a,
    ):
        assert receive(on_b, time.monotonic() + 60)["type"] == "hello"
        assert receive(on_a, time.monotonic() + 60)["type"] == "hello"
        both_listening(two, [on_b, on_a])
        with connect(two.a.ws("/api/v1/ingest/bridge"), additional_headers=headers) as bridge:
            for body in batches:
                bridge.send(json.dumps(body))
                assert json.loads(bridge.recv(timeout=60))["type"] == "ack"
        seen = {"b": until(on_b, "trial_complete"), "a": until(on_a, "trial_complete")}
    for where, messages in seen.items():
        seq = [s for m in messages if m["type"] == "samples" for s in m["seq"]]
        assert seq == sorted(set(seq)), f"samples on {where} repeated or out of order"
        assert seq[-1] == last_seq, where  # the newest sample is never decimated away
        incisions = [m["index"] for m in messages if m["type"] == "incision"]
        assert incisions == list(range(1, 13)), where
        assert messages[-1] == {"type": "trial_complete", "incisions": 12, "trial_id": trial}
    # A's own browsers got everything from its hub; B's the same events through Redis
    events = {w: [m for m in ms if m["type"] == "incision"] for w, ms in seen.items()}
    assert events["b"] == events["a"]


def another_recording_trial(two: TwoServers, label: str) -> int:
    """A new recording trial of the site's subject (the module's first one is used up)."""
    engine = make_engine(two.site.database_url)
    try:
        with make_session_factory(engine)() as session:
            subject_id = session.get(Trial, two.site.trial_id).subject_id
            trial = factories.recording_trial(session, subject_id, label=label, attempt=3)
            session.commit()
            return trial.id
    finally:
        engine.dispose()


CARDS_AND_TRACE = """() => {
  const live = window.forceskillLive;
  return document.querySelectorAll("#incisions .mini-plot").length === 12
    && document.getElementById("incision-count").textContent === "12"
    && live.force.length > 100;
}"""


def test_chromium_on_b_draws_the_trace_and_cards_of_a_trial_bridged_to_a(
    two: TwoServers, page
) -> None:  # type: ignore[no-untyped-def]
    trial = another_recording_trial(two, "S01-browser")
    browser_login(page, two.b, two.site.emails["trainee"])
    frames = open_live_page(page, two.b, trial, two.redis, two.prefix)
    headers = bearer(two.site.token)
    with connect(two.a.ws("/api/v1/ingest/bridge"), additional_headers=headers) as bridge:
        for body in reference_batches(trial, stream_id="two-servers-browser"):
            bridge.send(json.dumps(body))
            assert json.loads(bridge.recv(timeout=60))["type"] == "ack"
    page.wait_for_function(CARDS_AND_TRACE, timeout=120_000)
    page.wait_for_function(
        "() => document.getElementById('live-status').textContent.startsWith('All incisions')",
        timeout=60_000,
    )
    cards = page.evaluate(
        """() => [...document.querySelectorAll("#incisions .mini-plot")].map((plot) => ({
          points: plot.data[0].y.length,
          unit: plot.layout.yaxis.title.text,
          range: plot.layout.yaxis.range.join(" "),
        }))"""
    )
    assert all(c["points"] > 10 and c["unit"] == "force (N)" for c in cards), cards
    assert len({c["range"] for c in cards}) == 1, "the cards do not share one y-scale"
    seq = [s for f in frames if f["type"] == "samples" for s in f["seq"]]
    assert seq == sorted(set(seq)) and seq, "samples on B repeated or out of order"


def _login(server: ServerProcess, email: str, password: str) -> tuple[int, dict]:
    """POST a login to ``server``: status and body."""
    body = json.dumps({"email": email, "password": password}).encode()
    request = urllib.request.Request(
        f"{server.url}/api/v1/auth/login", body, {"Content-Type": "application/json"}
    )
    try:
        with urllib.request.urlopen(request, timeout=60) as answer:
            return answer.status, json.load(answer)
    except urllib.error.HTTPError as refused:
        return refused.code, json.load(refused)


def test_failed_logins_on_either_process_count_together(two: TwoServers) -> None:
    other = two.site.emails["other"]
    for server in (two.a, two.b, two.a):  # below the free failures: each is checked, none waits
        assert _login(server, other, "wrong password!")[0] == 401
    counted = two.redis.hget(f"{two.prefix}:login:count", key_digest(f"{other}|127.0.0.1"))
    assert counted == b"3"

    # Another process (here, the test) backs an account off for 256 s: both servers refuse it.
    instructor = two.site.emails["instructor"]
    shared = RedisLoginBackoff(two.redis, two.prefix, FREE_FAILURES)
    for _ in range(FREE_FAILURES + 8):  # 2**8 s after the last
        shared.fail(f"{instructor}|127.0.0.1")
    for server in (two.a, two.b):
        status, body = _login(server, instructor, factories.PASSWORD)
        assert status == 429, body
        assert 60 < body["error"]["details"]["retry_after_s"] <= 256
    shared.succeed(f"{instructor}|127.0.0.1")
    assert _login(two.b, instructor, factories.PASSWORD)[0] == 200
    assert _login(two.a, other, factories.PASSWORD)[0] == 200  # a success clears the count
    assert two.redis.hget(f"{two.prefix}:login:count", key_digest(f"{other}|127.0.0.1")) is None
