"""The broker between server processes: Redis when ``FORCESKILL_BROKER_URL`` is set, else none.

* :mod:`.live`: live fan-out. Each process publishes its ingest's live messages on
  ``<prefix>:live:<trial_id>`` and one subscriber thread per process delivers the other
  processes' messages to its local :class:`~forceskill.services.ingest.live.LiveHub`.
* :mod:`.login_limiter`: the failed-login back-off shared by every process (atomic Lua scripts).
* :mod:`.runtime`: :class:`~.runtime.Broker`, what a server process builds from its settings
  and runs for its lifetime.

Nothing here is durable: stored data stays in the database; Redis carries what is live.
"""

from __future__ import annotations

import redis

CONNECT_TIMEOUT_S = 5.0
"""How long a Redis connect or command may take before it counts as a broker outage."""


def redis_client(url: str, name: str | None = None) -> redis.Redis:
    """A thread-safe Redis client (a connection pool) on ``url`` with bounded timeouts; its
    connections carry ``name`` in Redis's ``CLIENT LIST``."""
    return redis.Redis.from_url(
        url,
        socket_connect_timeout=CONNECT_TIMEOUT_S,
        socket_timeout=CONNECT_TIMEOUT_S,
        health_check_interval=30,
        client_name=name,
    )
