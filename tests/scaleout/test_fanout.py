"""Live fan-out and the login limiter on a real Redis (127.0.0.1:6379), each test under a fresh
key prefix: two brokers stand for two server processes."""

from __future__ import annotations

import asyncio
import itertools
import json
import os
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import redis
from fastapi.testclient import TestClient
from tests.databases import new_migrated_sqlite
from tests.event_loop import run_coroutine

from forceskill.api.app import create_app
from forceskill.api.ratelimit import LoginBackoff
from forceskill.services.broker import broker_for, redis_client
from forceskill.services.broker.live import (
    MAX_ENVELOPE_BYTES,
    SAMPLES_PER_ENVELOPE,
    LivePublisher,
    LiveSubscriber,
    decode_envelope,
    encode_envelope,
    merge_samples,
)
from forceskill.services.broker.login_limiter import RedisLoginBackoff
from forceskill.services.broker.runtime import Broker
from forceskill.services.ingest.live import LiveHub, Subscription
from forceskill.settings import Settings

REDIS_URL = os.environ.get("FORCESKILL_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def client() -> Iterator[redis.Redis]:
    """A client of the test Redis; skipped when it is not running (required in CI)."""
    client = redis_client(REDIS_URL)
    try:
        client.ping()
    except redis.RedisError:
        if os.environ.get("CI"):
            pytest.fail("Redis on 127.0.0.1:6379 is required in CI")
        pytest.skip("Redis on 127.0.0.1:6379 is not reachable")
    yield client
    client.close()


@pytest.fixture
def prefix(client: redis.Redis) -> Iterator[str]:
    """A key prefix no other test uses; its keys are deleted afterwards."""
    name = f"test-{uuid.uuid4().hex[:12]}"
    yield name
    for key in client.scan_iter(match=f"{name}:*"):
        client.delete(key)


@pytest.fixture
def brokers(prefix: str) -> Iterator[tuple[Broker, Broker]]:
    """Two running brokers on one prefix (two processes), subscribed before the test starts."""
    pair = (Broker(REDIS_URL, prefix), Broker(REDIS_URL, prefix))
    for broker in pair:
        broker.start()
    for broker in pair:
        assert broker.subscriber.ready.wait(30), "the subscriber never subscribed"
    yield pair
    for broker in pair:
        broker.close()


async def _collect(subscription: Subscription, done: Callable[[list[dict]], bool]) -> list[dict]:
    """Messages of ``subscription`` until ``done`` says enough (30 s deadline)."""
    received: list[dict] = []
    async with asyncio.timeout(30):
        while not done(received):
            received.append(await subscription.get())
    return received


def _until_type(kind: str) -> Callable[[list[dict]], bool]:
    """A stop condition: the last message received is of type ``kind``."""
    return lambda received: bool(received) and received[-1]["type"] == kind


# -- envelopes -------------------------------------------------------------------------------


def test_an_envelope_round_trips_and_malformed_ones_are_refused() -> None:
    event = {"type": "incision", "index": 3, "profile_n": [0.5] * 400}
    payload = encode_envelope("a" * 32, 7, 12, {"event": event})
    assert payload is not None
    decoded = decode_envelope(payload)
    assert decoded is not None and (decoded.origin, decoded.n, decoded.trial_id) == (
        "a" * 32,
        7,
        12,
    )
    assert decoded.event == event and decoded.samples is None
    samples = encode_envelope(
        "b", 1, 3, {"samples": {"seq": [1, 2], "t": [0, 0.1], "force_n": [1, 2]}}
    )
    assert samples is not None and decode_envelope(samples).samples == ([1, 2], [0, 0.1], [1, 2])
    assert encode_envelope("a", 1, 1, {"event": {"type": "x", "v": float("nan")}}) is None
    assert (
        encode_envelope("a", 1, 1, {"event": {"type": "x", "s": "x" * MAX_ENVELOPE_BYTES}}) is None
    )
    good = {"v": 1, "origin": "a", "n": 1, "trial_id": 1, "event": {"type": "x"}}
    for broken in (
        {**good, "v": 2},
        {**good, "n": 0},
        {**good, "n": True},
        {**good, "trial_id": 2**31},
        {**good, "origin": ""},
        {**good, "event": {"no": "type"}},
        {
            **{k: v for k, v in good.items() if k != "event"},
            "samples": {"seq": [1], "t": [], "force_n": [1]},
        },
        {
            **{k: v for k, v in good.items() if k != "event"},
            "samples": {"seq": ["1"], "t": [0], "force_n": [1]},
        },
    ):
        assert decode_envelope(json.dumps(broken).encode()) is None, broken
    assert decode_envelope(b"not json") is None
    assert decode_envelope(b"[1]") is None


# -- fan-out between two processes ------------------------------------------------------------


def test_events_and_samples_reach_the_other_process_in_order_and_once_here(
    brokers: tuple[Broker, Broker],
) -> None:
    here, there = brokers

    async def scenario() -> tuple[list[dict], list[dict], list[dict]]:
        local = here.hub.subscribe(5)
        remote = there.hub.subscribe(5)
        for k in range(60):  # 2 s of a 30 Hz stream, one sample at a time
            here.hub.publish_samples(5, [k], [k / 30], [0.1 * k])
            if k % 20 == 19:
                here.hub.publish(5, {"type": "incision", "index": k // 20 + 1, "trial_id": 5})
        here.hub.publish(5, {"type": "trial_complete", "trial_id": 5})
        got_remote = await _collect(remote, _until_type("trial_complete"))
        # The other process answers; Redis orders it after all of ours, so once it is here our
        # subscriber has read (and dropped) every envelope we sent: any repeat would be queued.
        there.hub.publish(5, {"type": "fitted", "trial_id": 5})
        got_local = await _collect(local, _until_type("fitted"))
        return (
            got_local[:-1],
            got_remote,
            [local.queue.get_nowait() for _ in range(local.queue.qsize())],
        )

    got_local, got_remote, late = run_coroutine(scenario())
    for received in (got_local, got_remote):
        seq = [s for m in received if m["type"] == "samples" for s in m["seq"]]
        assert seq == list(range(60))  # every sample once, in order
        assert [m["index"] for m in received if m["type"] == "incision"] == [1, 2, 3]
        incision_at = [i for i, m in enumerate(received) if m["type"] == "incision"]
        # each incision comes after the samples that preceded it
        assert [
            max(s for m in received[:i] if m["type"] == "samples" for s in m["seq"])
            for i in incision_at
        ] == [19, 39, 59]
    assert late == []
    deadline = time.monotonic() + 30
    while here.subscriber.delivered < 1:  # the reply is counted just after it is delivered
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert here.subscriber.delivered == 1  # only the reply: its own envelopes were dropped
    assert there.subscriber.delivered > 0 and there.publisher.lost == 0


def test_a_stream_whose_analysis_moves_repeats_no_sample_to_any_browser(
    brokers: tuple[Broker, Broker],
) -> None:
    """Process A analyses seq 0-29 of a stream, then B takes the stream over and (resuming from
    what was flushed) publishes 20-49 again and on: every browser sees 0-49 once, in order; a
    new stream of the same trial starting again at 0 is not held back."""
    here, there = brokers

    def piece(first: int, last: int) -> tuple[list[int], list[float], list[float]]:
        seq = list(range(first, last + 1))
        return seq, [s / 30 for s in seq], [0.1 * s for s in seq]

    async def scenario() -> tuple[list[dict], list[dict]]:
        on_a, on_b = here.hub.subscribe(11), there.hub.subscribe(11)
        here.hub.publish_samples(11, *piece(0, 29), "bridge-1")
        seen_b = await _collect(on_b, lambda r: sum(len(m["seq"]) for m in r) >= 30)
        there.hub.publish_samples(11, *piece(20, 49), "bridge-1")
        there.hub.publish_samples(11, *piece(0, 4), "bridge-2")
        there.hub.publish(11, {"type": "trial_complete", "trial_id": 11})
        seen_b += await _collect(on_b, _until_type("trial_complete"))
        return await _collect(on_a, _until_type("trial_complete")), seen_b

    for received in run_coroutine(scenario()):
        seq = [s for m in received if m["type"] == "samples" for s in m["seq"]]
        assert seq[:50] == list(range(50)) and seq[50:] == list(range(5)), seq


def test_a_large_piece_of_samples_is_split_into_bounded_envelopes(
    brokers: tuple[Broker, Broker],
) -> None:
    here, there = brokers
    n = SAMPLES_PER_ENVELOPE * 3 + 17

    async def scenario() -> list[dict]:
        remote = there.hub.subscribe(9)
        seq = list(range(n))
        here.hub.publish_samples(9, seq, [s / 1000 for s in seq], [float(s) for s in seq])
        here.hub.publish(9, {"type": "trial_complete", "trial_id": 9})
        return await _collect(remote, _until_type("trial_complete"))

    received = run_coroutine(scenario())
    samples = [m for m in received if m["type"] == "samples"]
    assert samples[-1]["seq"][-1] == n - 1 and samples[-1]["force_n"][-1] == float(n - 1)
    assert all(b["seq"][0] > a["seq"][-1] for a, b in itertools.pairwise(samples))
    deadline = time.monotonic() + 30
    while there.subscriber.delivered < 5:  # 4 envelopes of samples, then the event
        assert time.monotonic() < deadline, there.subscriber.delivered
        time.sleep(0.01)
    assert there.subscriber.delivered == 5 and there.subscriber.refused == 0


def test_a_subscriber_whose_connection_is_killed_resubscribes_and_delivers_again(
    brokers: tuple[Broker, Broker], client: redis.Redis
) -> None:
    here, there = brokers
    name = f"forceskill:{there.prefix}:{there.origin[:12]}"
    subscribed = [c for c in client.client_list() if c["name"] == name and int(c["psub"]) > 0]
    assert len(subscribed) == 1
    client.client_kill_filter(_id=subscribed[0]["id"])

    async def scenario() -> dict:
        remote = there.hub.subscribe(8)
        async with asyncio.timeout(60):
            n = 0
            while remote.queue.empty():  # published until the resubscribed reader passes one on
                n += 1
                here.hub.publish(8, {"type": "incision", "index": n, "trial_id": 8})
                await asyncio.sleep(0.2)
        return await remote.get()

    assert run_coroutine(scenario())["type"] == "incision"
    again = [c for c in client.client_list() if c["name"] == name and int(c["psub"]) > 0]
    assert len(again) == 1 and again[0]["id"] != subscribed[0]["id"]


def test_a_subscriber_drops_its_own_old_and_repeated_envelopes(prefix: str) -> None:
    hub = LiveHub()
    subscriber = LiveSubscriber(redis_client(REDIS_URL), prefix, "me", hub)

    async def scenario() -> list[dict]:
        watching = hub.subscribe(4)
        for origin, n, index in [("other", 1, 1), ("other", 1, 1), ("me", 2, 99), ("other", 3, 2),
                                 ("other", 2, 98), ("third", 1, 3)]:  # fmt: skip
            payload = encode_envelope(origin, n, 4, {"event": {"type": "incision", "index": index}})
            assert payload is not None
            subscriber.receive(payload)
        subscriber.receive(b"{}")
        await asyncio.sleep(0)
        return [watching.queue.get_nowait() for _ in range(watching.queue.qsize())]

    assert [m["index"] for m in run_coroutine(scenario())] == [1, 2, 3]
    assert subscriber.delivered == 3 and subscriber.refused == 1


def test_publishing_never_blocks_ingest_when_redis_is_down_or_the_queue_is_full() -> None:
    unreachable = redis.Redis(host="127.0.0.1", port=1, socket_connect_timeout=1)
    queued = LivePublisher(unreachable, "p", "o", queue_size=4)
    for k in range(10):  # not started: the queue keeps the newest 4
        queued.send(1, {"type": "incision", "index": k})
    assert queued.dropped == 6
    queued.start()
    deadline = time.monotonic() + 30
    while queued.lost < 4:
        assert time.monotonic() < deadline, "the publisher did not give up on the batch"
        time.sleep(0.05)
    queued.send_samples(1, [1, 2], [0.0, 0.1], [1.0, 2.0])  # still returns at once
    queued.close()
    assert queued.sent == 0


# -- the login limiter, in memory and on Redis ------------------------------------------------


class FrozenClock:
    """A clock the test moves by hand."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def _waits(limiter: LoginBackoff | RedisLoginBackoff, clock: FrozenClock) -> list[float]:
    """The waits a fixed sequence of failures, passing time and a success produce."""
    seen = []
    for _ in range(3):
        limiter.fail("a@x|10.0.0.1")
        seen.append(limiter.wait_s("a@x|10.0.0.1"))
    clock.now += 1.0
    seen.append(limiter.wait_s("a@x|10.0.0.1"))
    limiter.fail("a@x|10.0.0.1")
    seen.append(limiter.wait_s("a@x|10.0.0.1", "b@x|10.0.0.1"))
    clock.now += 0.5
    seen.append(limiter.wait_s("a@x|10.0.0.1"))
    limiter.succeed("a@x|10.0.0.1")
    seen.append(limiter.wait_s("a@x|10.0.0.1"))
    for _ in range(20):
        limiter.fail("c@x|10.0.0.1")
    seen.append(limiter.wait_s("c@x|10.0.0.1"))
    clock.now += 3601
    seen.append(limiter.wait_s("c@x|10.0.0.1"))
    return seen


def test_the_redis_limiter_behaves_like_the_in_memory_one(client: redis.Redis, prefix: str) -> None:
    memory_clock, redis_clock = FrozenClock(), FrozenClock()
    in_memory = _waits(LoginBackoff(3, clock=memory_clock), memory_clock)
    on_redis = _waits(RedisLoginBackoff(client, prefix, 3, clock=redis_clock), redis_clock)
    assert on_redis == pytest.approx(in_memory)
    assert in_memory[2] == 1.0 and in_memory[4] == 2.0 and in_memory[-2] == 900.0


def test_the_redis_limiter_is_shared_bounded_and_forgets(client: redis.Redis, prefix: str) -> None:
    clock = FrozenClock()
    one = RedisLoginBackoff(client, prefix, 2, max_keys=100, clock=clock)
    other = RedisLoginBackoff(client, prefix, 2, max_keys=100, clock=clock)  # another process
    one.fail("a@x|10.0.0.1")
    other.fail("a@x|10.0.0.1")
    assert one.wait_s("a@x|10.0.0.1") == other.wait_s("a@x|10.0.0.1") == 1.0
    for k in range(500):
        one.fail(f"user{k}@x|10.0.{k // 256}.{k % 256}")
    assert len(one) == len(other) == 100
    assert all("@" not in key.decode() for key in client.hkeys(f"{prefix}:login:count"))
    assert client.pttl(f"{prefix}:login:last") > 0  # idle state expires on its own
    clock.now += 3601
    assert other.wait_s("anything") == 0 and len(one) == 0


def test_the_redis_limiter_uses_the_redis_clock_by_default(
    client: redis.Redis, prefix: str
) -> None:
    limiter = RedisLoginBackoff(client, prefix, 1, base_wait_s=600.0)
    limiter.fail("a@x|10.0.0.1")
    assert 0 < limiter.wait_s("a@x|10.0.0.1") <= 600.0
    limiter.succeed("a@x|10.0.0.1")
    assert limiter.wait_s("a@x|10.0.0.1") == 0


# -- the app ---------------------------------------------------------------------------------


def _broker_threads() -> set[threading.Thread]:
    """Live publisher and subscriber threads running in this process."""
    return {t for t in threading.enumerate() if t.name in ("live-publisher", "live-subscriber")}


def test_the_app_runs_its_broker_for_its_lifetime_and_none_when_embedded(
    tmp_path: Path, prefix: str
) -> None:
    url = f"sqlite:///{tmp_path / 'app.db'}"
    new_migrated_sqlite(url)
    before = _broker_threads()
    app = create_app(
        Settings(database_url=url, secret_key="k" * 48, broker_url=REDIS_URL, broker_prefix=prefix)
    )
    broker = app.state.broker
    assert app.state.live_hub is broker.hub and broker.hub.relay is broker.publisher
    assert isinstance(app.state.login_limiter, RedisLoginBackoff)
    with TestClient(app):
        assert broker.subscriber.ready.wait(30)
        started = _broker_threads() - before
        assert len(started) == 2
    assert not any(thread.is_alive() for thread in started)  # the lifespan stopped both
    app.state.engine.dispose()
    embedded = create_app(Settings(database_url=url, secret_key="k" * 48))
    assert embedded.state.broker is None and embedded.state.live_hub.relay is None
    assert isinstance(embedded.state.login_limiter, LoginBackoff)
    embedded.state.engine.dispose()


# -- settings --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "url", ["http://127.0.0.1:6379", "redis://", "127.0.0.1:6379", "unix:///tmp/r.sock"]
)
def test_only_redis_urls_are_accepted_as_the_broker(url: str) -> None:
    with pytest.raises(ValueError, match="redis:// or rediss://"):
        Settings(broker_url=url)


@pytest.mark.parametrize("prefix", ["", "a b", "a:b", "a*", "-a", "x" * 41])
def test_the_broker_prefix_is_a_short_code(prefix: str) -> None:
    with pytest.raises(ValueError):
        Settings(broker_prefix=prefix)


def test_an_empty_broker_url_means_embedded() -> None:
    assert Settings(broker_url="").broker_url is None
    assert broker_for(Settings(broker_url=" ")) is None
    assert Settings(broker_url="rediss://h:6380/1").broker_url == "rediss://h:6380/1"


BLOCKED_REDIS = """
import sys
sys.modules["redis"] = None  # as if the scale extra were not installed
from forceskill.api.app import create_app
from forceskill.services.broker import BrokerUnavailable
from forceskill.settings import Settings
url = sys.argv[1]
create_app(Settings(database_url=url, secret_key="k" * 48))
try:
    create_app(Settings(database_url=url, secret_key="k" * 48, broker_url="redis://h:6379/0"))
except BrokerUnavailable as refused:
    print(refused)
"""


def test_the_embedded_app_needs_no_redis_client(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'plain.db'}"
    ran = subprocess.run(
        [sys.executable, "-c", BLOCKED_REDIS, url], capture_output=True, text=True, timeout=300
    )
    assert ran.returncode == 0, ran.stderr
    assert "pip install 'forceskill[scale]'" in ran.stdout


def _samples(first: int, n: int, stream: str | None = "s") -> dict:
    seq = list(range(first, first + n))
    named = {} if stream is None else {"stream": stream}
    return {"samples": {"seq": seq, "t": [s / 1000 for s in seq], "force_n": [0.5] * n, **named}}


def test_queued_samples_go_out_merged_in_order_and_bounded() -> None:
    event = {"event": {"type": "incision"}}
    bodies = [
        (1, _samples(0, 3)),
        (1, _samples(3, 2)),
        (2, _samples(0, 4)),  # another trial
        (2, _samples(4, 1, stream="other")),  # another stream
        (2, event),
        (2, _samples(5, SAMPLES_PER_ENVELOPE - 1, stream="other")),
        (2, _samples(SAMPLES_PER_ENVELOPE + 4, 2, stream="other")),  # would pass the bound
    ]
    merged = merge_samples(bodies)
    shape = [
        (trial, body["samples"]["seq"][0], len(body["samples"]["seq"]))
        if "samples" in body
        else (trial, "event", 0)
        for trial, body in merged
    ]
    assert shape == [
        (1, 0, 5),
        (2, 0, 4),
        (2, 4, 1),
        (2, "event", 0),
        (2, 5, SAMPLES_PER_ENVELOPE - 1),
        (2, SAMPLES_PER_ENVELOPE + 4, 2),
    ]
    assert merged[0][1]["samples"]["t"] == [0.0, 0.001, 0.002, 0.003, 0.004]
