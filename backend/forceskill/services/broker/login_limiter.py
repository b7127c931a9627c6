"""The failed-login back-off on Redis, shared by every server process.

Same rule as the in-memory :class:`forceskill.api.ratelimit.LoginBackoff` (the formula is
:func:`backoff_wait_s`, used by both): after ``free_failures`` failures a key waits
``base_wait_s``, doubling with each further failure up to ``max_wait_s``; a success clears the
key; a key is forgotten ``forget_after_s`` after its last failure; at most ``max_keys`` are held
(the least recently failed are dropped first). State is two Redis keys, updated atomically by
Lua scripts: a hash ``<prefix>:login:count`` (failures per key) and a sorted set
``<prefix>:login:last`` (time of the last failure). Keys are stored as SHA-256 digests, so
Redis holds no email address. Times are Redis's own clock (``TIME``), the one clock every
process shares, unless a test injects one.

While Redis is unreachable every call raises :class:`~forceskill.services.errors.ServiceUnavailable`
(503): login fails closed, since skipping the limiter would let password guessing through
unchecked, and the request's transaction (a login session it opened) is rolled back. The outage
is logged once when it starts and once when it ends, not per attempt.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

from forceskill.services.broker import broker_down

if TYPE_CHECKING:
    import redis

logger = logging.getLogger(__name__)

_EXPIRE = """
local cutoff = now - tonumber(ARGV[2])
local old = redis.call('ZRANGEBYSCORE', KEYS[2], '-inf', '(' .. cutoff)
for _, member in ipairs(old) do redis.call('HDEL', KEYS[1], member) end
redis.call('ZREMRANGEBYSCORE', KEYS[2], '-inf', '(' .. cutoff)
"""

_NOW = """
local now = tonumber(ARGV[1])
if not now then
  local t = redis.call('TIME')
  now = tonumber(t[1]) + tonumber(t[2]) / 1000000
end
"""

FAIL_SCRIPT = (
    _NOW
    + _EXPIRE
    + """
for i = 4, #ARGV do
  redis.call('HINCRBY', KEYS[1], ARGV[i], 1)
  redis.call('ZADD', KEYS[2], now, ARGV[i])
end
local extra = redis.call('ZCARD', KEYS[2]) - tonumber(ARGV[3])
if extra > 0 then
  local gone = redis.call('ZRANGE', KEYS[2], 0, extra - 1)
  for _, member in ipairs(gone) do redis.call('HDEL', KEYS[1], member) end
  redis.call('ZREMRANGEBYRANK', KEYS[2], 0, extra - 1)
end
local ttl = math.ceil(tonumber(ARGV[2]) * 1000)
redis.call('PEXPIRE', KEYS[1], ttl)
redis.call('PEXPIRE', KEYS[2], ttl)
return 1
"""
)
"""ARGV: now ('' for Redis time), forget_after_s, max_keys, key digests. Counts the failures."""

WAIT_SCRIPT = (
    _NOW
    + _EXPIRE
    + """
local out = {string.format('%.6f', now)}
for i = 3, #ARGV do
  table.insert(out, redis.call('HGET', KEYS[1], ARGV[i]) or '')
  table.insert(out, redis.call('ZSCORE', KEYS[2], ARGV[i]) or '')
end
return out
"""
)
"""ARGV: now ('' for Redis time), forget_after_s, key digests. Returns now, then count and last
failure time of each key ('' when it has none)."""


def backoff_wait_s(
    count: int,
    last: float,
    now: float,
    *,
    free_failures: int,
    base_wait_s: float,
    max_wait_s: float,
) -> float:
    """Seconds a key with ``count`` failures, the last at ``last``, must still wait at ``now``."""
    beyond = count - free_failures  # 0 right after the last free failure
    if beyond < 0:
        return 0.0
    delay = min(max_wait_s, base_wait_s * 2.0**beyond)
    return max(0.0, last + delay - now)


def key_digest(key: str) -> str:
    """What Redis stores for a limiter key (no email address in Redis)."""
    return hashlib.sha256(key.encode()).hexdigest()[:32]


class RedisLoginBackoff:
    """How long each key must still wait, from its recent failures, in Redis (module docstring)."""

    def __init__(
        self,
        client: redis.Redis,
        prefix: str,
        free_failures: int,
        *,
        base_wait_s: float = 1.0,
        max_wait_s: float = 900.0,
        forget_after_s: float = 3600.0,
        max_keys: int = 10_000,
        clock: Callable[[], float] | None = None,
    ) -> None:
        self.client = client
        self.free_failures = free_failures
        self.base_wait_s = base_wait_s
        self.max_wait_s = max_wait_s
        self.forget_after_s = forget_after_s
        self.max_keys = max_keys
        self.clock = clock
        self._keys = [f"{prefix}:login:count", f"{prefix}:login:last"]
        self._fail = client.register_script(FAIL_SCRIPT)
        self._wait = client.register_script(WAIT_SCRIPT)
        self._outage = False

    @contextmanager
    def _on_redis(self) -> Iterator[None]:
        """Run Redis commands; a Redis error becomes the 503 of an unavailable broker."""
        from redis import RedisError  # the 'scale' extra, installed when a broker is configured

        try:
            yield
        except RedisError as exc:
            if not self._outage:
                logger.warning("login limiter: Redis unavailable (%s); logins refused", exc)
            self._outage = True
            raise broker_down("logins are refused while failed ones cannot be counted") from exc
        if self._outage:
            logger.info("login limiter: Redis reachable again")
        self._outage = False

    def _now(self) -> str:
        """The injected clock's time for the scripts, or '' for Redis's own clock."""
        return "" if self.clock is None else repr(float(self.clock()))

    def __len__(self) -> int:
        """Keys with recent failures."""
        with self._on_redis():
            return int(self.client.zcard(self._keys[1]))

    def wait_s(self, *keys: str) -> float:
        """Seconds before any of ``keys`` may try again (0 when all may)."""
        digests = [key_digest(k) for k in keys]
        with self._on_redis():
            reply = self._wait(self._keys, [self._now(), self.forget_after_s, *digests])
        now = float(reply[0])
        waits = [
            backoff_wait_s(
                int(count),
                float(last),
                now,
                free_failures=self.free_failures,
                base_wait_s=self.base_wait_s,
                max_wait_s=self.max_wait_s,
            )
            for count, last in zip(reply[1::2], reply[2::2], strict=True)
            if count and last
        ]
        return max(waits, default=0.0)

    def fail(self, *keys: str) -> None:
        """Count a failure of each of ``keys`` now."""
        digests = [key_digest(k) for k in keys]
        with self._on_redis():
            self._fail(self._keys, [self._now(), self.forget_after_s, self.max_keys, *digests])

    def succeed(self, *keys: str) -> None:
        """Clear ``keys`` (a successful login)."""
        digests = [key_digest(k) for k in keys]
        with self._on_redis(), self.client.pipeline(transaction=True) as pipe:
            pipe.hdel(self._keys[0], *digests)
            pipe.zrem(self._keys[1], *digests)
            pipe.execute()
