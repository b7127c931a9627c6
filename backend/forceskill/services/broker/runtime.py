"""One server process's link to the broker: its Redis client, live publisher and subscriber."""

from __future__ import annotations

import redis

from forceskill.services.broker import redis_client
from forceskill.services.broker.live import (
    LivePublisher,
    LiveSubscriber,
    ViewerPresence,
    new_origin,
)
from forceskill.services.ingest.live import LiveHub


class Broker:
    """Redis for one process: the live hub it relays through, and the threads that run it.

    Build it with :func:`forceskill.services.broker.broker_for`; ``start`` at start-up, ``close`` at
    shutdown (after ingest has stopped, so its last messages go out).
    """

    def __init__(self, url: str, prefix: str) -> None:
        self.origin = new_origin()
        self.client = redis_client(url, name=f"forceskill:{prefix}:{self.origin[:12]}")
        self.prefix = prefix
        self.publisher = LivePublisher(self.client, prefix, self.origin)
        self.presence = ViewerPresence(self.client, prefix, self.origin)
        self.hub = LiveHub(relay=self.publisher, presence=self.presence)
        self.subscriber = LiveSubscriber(self.client, prefix, self.origin, self.hub, self.presence)

    def start(self) -> None:
        """Start relaying and receiving live messages."""
        self.publisher.start()
        self.subscriber.start()

    def reachable(self) -> bool:
        """Whether Redis answers a ping now (within the client's timeouts)."""
        try:
            return bool(self.client.ping())
        except redis.RedisError:
            return False

    def close(self, timeout: float = 5.0) -> None:
        """Send what is queued, stop both threads and release the connections."""
        self.subscriber.close(timeout)
        self.publisher.close(timeout)
        self.client.close()
