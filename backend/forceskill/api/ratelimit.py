"""Exponential back-off after failed logins, per (account, client address), in bounded memory.

After `free_failures` failures a key waits `base_wait_s` before its next try, and each further
failure doubles the wait (1 s, 2 s, 4 s ... up to `max_wait_s`): never a hard lock-out. A
success clears the key. Keys are forgotten `forget_after_s` after their last failure, and at
most `max_keys` are held (the least recently failed are dropped first), so the limiter's memory
is bounded whatever the traffic. This one is per process (the embedded default); with
``FORCESKILL_BROKER_URL`` every process shares :class:`RedisLoginBackoff` instead, the same
rule on Redis (:func:`login_limiter` chooses).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from forceskill.services.broker.login_limiter import RedisLoginBackoff, backoff_wait_s
from forceskill.settings import Settings

if TYPE_CHECKING:
    from forceskill.services.broker.runtime import Broker


class LoginLimiter(Protocol):
    """What the login route asks of a limiter (in memory or on Redis)."""

    def wait_s(self, *keys: str) -> float:
        """Seconds before any of ``keys`` may try again."""

    def fail(self, *keys: str) -> None:
        """Count a failure of each key."""

    def succeed(self, *keys: str) -> None:
        """Clear the keys."""


def login_limiter(settings: Settings, broker: Broker | None) -> LoginLimiter:
    """The shared Redis limiter when a broker is configured, else one in this process."""
    if broker is None:
        return LoginBackoff(settings.login_attempts_per_minute)
    return RedisLoginBackoff(broker.client, broker.prefix, settings.login_attempts_per_minute)


@dataclass
class _Failures:
    count: int
    last: float


class LoginBackoff:
    """How long each key must still wait, from its recent failures."""

    def __init__(
        self,
        free_failures: int,
        *,
        base_wait_s: float = 1.0,
        max_wait_s: float = 900.0,
        forget_after_s: float = 3600.0,
        max_keys: int = 10_000,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.free_failures = free_failures
        self.base_wait_s = base_wait_s
        self.max_wait_s = max_wait_s
        self.forget_after_s = forget_after_s
        self.max_keys = max_keys
        self.clock = clock
        self._keys: OrderedDict[str, _Failures] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._keys)

    def _wait(self, failures: _Failures, now: float) -> float:
        return backoff_wait_s(
            failures.count,
            failures.last,
            now,
            free_failures=self.free_failures,
            base_wait_s=self.base_wait_s,
            max_wait_s=self.max_wait_s,
        )

    def _expire(self, now: float) -> None:
        while self._keys:
            key, oldest = next(iter(self._keys.items()))
            if now - oldest.last <= self.forget_after_s:
                return
            del self._keys[key]

    def wait_s(self, *keys: str) -> float:
        """Seconds before any of `keys` may try again (0 when all may)."""
        now = self.clock()
        with self._lock:
            self._expire(now)
            return max((self._wait(self._keys[k], now) for k in keys if k in self._keys), default=0)

    def fail(self, *keys: str) -> None:
        now = self.clock()
        with self._lock:
            self._expire(now)
            for key in keys:
                failures = self._keys.pop(key, None) or _Failures(0, now)
                failures.count += 1
                failures.last = now
                self._keys[key] = failures
            while len(self._keys) > self.max_keys:
                self._keys.popitem(last=False)

    def succeed(self, *keys: str) -> None:
        with self._lock:
            for key in keys:
                self._keys.pop(key, None)
