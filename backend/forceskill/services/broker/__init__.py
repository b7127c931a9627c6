"""The broker between server processes: Redis when ``FORCESKILL_BROKER_URL`` is set, else none.

* :mod:`.live`: live fan-out. Each process publishes its ingest's live messages on
  ``<prefix>:live:<trial_id>`` and one subscriber thread per process delivers the other
  processes' messages to its local :class:`~forceskill.services.ingest.live.LiveHub`.
* :mod:`.login_limiter`: the failed-login back-off shared by every process (atomic Lua scripts).
* :mod:`.runtime`: :class:`~.runtime.Broker`, what a server process builds from its settings
  and runs for its lifetime.

Nothing here is durable: stored data stays in the database; Redis carries what is live.
The Redis client (the ``scale`` extra) is imported only when a broker is configured, so the
embedded default runs without it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from forceskill.services.errors import ServiceUnavailable
from forceskill.settings import Settings

if TYPE_CHECKING:
    import redis

    from forceskill.services.broker.runtime import Broker

CONNECT_TIMEOUT_S = 5.0
"""How long a Redis connect or command may take before it counts as a broker outage."""


class BrokerUnavailable(RuntimeError):
    """A broker is configured but the Redis client is not installed."""


def broker_down(refused: str) -> ServiceUnavailable:
    """The 503 of a request the broker's outage refuses: ``refused`` says what, and whether
    anything was changed; it never holds the broker's URL (which may carry its password)."""
    return ServiceUnavailable(
        f"the broker (Redis) is unavailable: {refused}; try again when it is back",
        {"service": "broker"},
    )


def broker_for(settings: Settings) -> Broker | None:
    """The broker of ``FORCESKILL_BROKER_URL`` for this process, or None when unset (embedded)."""
    if settings.broker_url is None:
        return None
    try:
        from forceskill.services.broker.runtime import Broker
    except ImportError as exc:
        raise BrokerUnavailable(
            "FORCESKILL_BROKER_URL needs the Redis client: pip install 'forceskill[scale]'"
        ) from exc
    return Broker(settings.broker_url, settings.broker_prefix)


def redis_client(url: str, name: str | None = None) -> redis.Redis:
    """A thread-safe Redis client (a connection pool) on ``url`` with bounded timeouts; its
    connections carry ``name`` in Redis's ``CLIENT LIST``."""
    import redis

    return redis.Redis.from_url(
        url,
        socket_connect_timeout=CONNECT_TIMEOUT_S,
        socket_timeout=CONNECT_TIMEOUT_S,
        health_check_interval=30,
        client_name=name,
    )
