"""Live viewers on another server process count (through Redis) when the ingest decides whether
a recording is abandoned; with Redis unreachable every trial counts as watched."""

from __future__ import annotations

import asyncio
import os
import time
import uuid
from collections.abc import Callable, Iterator

import pytest
import redis
from tests.event_loop import run_coroutine

from forceskill.services.broker import redis_client
from forceskill.services.broker.live import ViewerPresence
from forceskill.services.broker.runtime import Broker

REDIS_URL = os.environ.get("FORCESKILL_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def prefix() -> Iterator[str]:
    """A key prefix of this test on the test Redis (skipped when it is not running, except in
    CI); its keys are deleted afterwards."""
    client = redis_client(REDIS_URL)
    try:
        client.ping()
    except redis.RedisError:
        if os.environ.get("CI"):
            pytest.fail("Redis on 127.0.0.1:6379 is required in CI")
        pytest.skip("Redis on 127.0.0.1:6379 is not reachable")
    name = f"test-{uuid.uuid4().hex[:12]}"
    yield name
    for key in client.scan_iter(match=f"{name}:*"):
        client.delete(key)
    client.close()


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def test_a_viewer_on_another_process_counts_until_it_leaves(prefix: str) -> None:
    here, there = Broker(REDIS_URL, prefix), Broker(REDIS_URL, prefix)
    for broker in (here, there):
        broker.start()
    try:

        async def watch() -> None:
            subscription = there.hub.subscribe(7)  # a browser on the other process
            try:
                await asyncio.to_thread(
                    wait_until, lambda: here.hub.watched(7), 30, "the viewer to be reported"
                )
                assert not here.hub.subscribers(7)  # none here: it is the other process's
                assert not here.hub.watched(8)
            finally:
                there.hub.unsubscribe(subscription)

        run_coroutine(watch())
        window = here.presence.window_s
        wait_until(lambda: not here.hub.watched(7), window + 30, "the report to run out")
    finally:
        for broker in (here, there):
            broker.close()


def test_an_unreachable_redis_counts_every_trial_as_watched() -> None:
    client = redis.Redis(host="127.0.0.1", port=1, socket_connect_timeout=0.5)
    presence = ViewerPresence(client, "nowhere", "me")
    assert presence.watched_elsewhere(3)
    client.close()
