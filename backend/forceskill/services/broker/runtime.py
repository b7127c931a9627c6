"""One server process's link to the broker: its Redis client, live publisher and subscriber."""

from __future__ import annotations

import redis

from forceskill.services.broker import redis_client
from forceskill.services.broker.live import LivePublisher, LiveSubscriber, new_origin
from forceskill.services.ingest.live import LiveHub
from forceskill.settings import Settings


class Broker:
    """Redis for one process: the live hub it relays through, and the threads that run it.

    Build it with :meth:`from_settings`; ``start`` at application start-up, ``close`` at
    shutdown (after ingest has stopped, so its last messages go out).
    """

    def __init__(self, client: redis.Redis, prefix: str) -> None:
        self.client = client
        self.prefix = prefix
        self.origin = new_origin()
        self.publisher = LivePublisher(client, prefix, self.origin)
        self.hub = LiveHub(relay=self.publisher)
        self.subscriber = LiveSubscriber(client, prefix, self.origin, self.hub)

    @classmethod
    def from_settings(cls, settings: Settings) -> Broker | None:
        """The broker of ``FORCESKILL_BROKER_URL``, or None when unset (embedded)."""
        if settings.broker_url is None:
            return None
        return cls(redis_client(settings.broker_url), settings.broker_prefix)

    def start(self) -> None:
        """Start relaying and receiving live messages."""
        self.publisher.start()
        self.subscriber.start()

    def close(self, timeout: float = 5.0) -> None:
        """Send what is queued, stop both threads and release the connections."""
        self.subscriber.close(timeout)
        self.publisher.close(timeout)
        self.client.close()
