"""The no-data watchdog of a serial session: a wrong or silent port never fails silently.

After ``warn_after_s`` without a valid sample (from the start, or since the last valid one) it
warns once, naming the port and what arrived instead: ``nothing``, ``garbage`` (bytes that are
no record of either protocol) or ``wrong_protocol`` (a scalpel speaking the other wire format
than the one forced, or some other device's text lines). After ``fail_after_s`` without a valid
sample it gives up, and the session stops itself as ``failed``. The clock is injected, so tests
drive it without waiting.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from forceskill.instrument.protocol import Protocol, SampleRecord, StreamParser

Received = Literal["nothing", "garbage", "wrong_protocol"]


@dataclass(frozen=True)
class WatchdogSettings:
    """When to warn and when to give up (seconds without a valid sample), and the clock."""

    warn_after_s: float = 2.0
    fail_after_s: float = 15.0
    clock: Callable[[], float] = time.monotonic

    def __post_init__(self) -> None:
        if not 0 < self.warn_after_s < self.fail_after_s:
            raise ValueError("need 0 < warn_after_s < fail_after_s")


@dataclass(frozen=True)
class Verdict:
    """A warning to send, or (``fail``) the reason the session ends."""

    fail: bool
    received: Received
    message: str


def classify(data: bytes, forced: Protocol | None) -> Received:
    """What ``data`` (the bytes since the last valid sample, or their tail) looks like."""
    if not data:
        return "nothing"
    if forced is not None:
        other = Protocol.TEXT if forced is Protocol.FRAMED else Protocol.FRAMED
        if any(isinstance(r, SampleRecord) for r in StreamParser(other).feed(data)):
            return "wrong_protocol"
    printable = sum(32 <= b < 127 or b in (9, 10, 13) for b in data)
    if printable >= 0.9 * len(data) and (b"\n" in data or b"\r" in data):
        return "wrong_protocol"
    return "garbage"


_WHAT = {
    "nothing": "nothing at all",
    "garbage": "only bytes that are not scalpel data (garbage)",
    "wrong_protocol": "data in another format (wrong protocol, or not a scalpel)",
}


class NoDataWatchdog:
    """Watch one port's valid samples (see the module docstring)."""

    def __init__(self, port: str, settings: WatchdogSettings | None = None) -> None:
        self.port = port
        self.settings = settings or WatchdogSettings()
        self._since = self.settings.clock()
        self._warned = False
        self._failed = False

    def valid_samples(self) -> None:
        """Valid samples arrived: the clock restarts and the warning re-arms."""
        self._since = self.settings.clock()
        self._warned = False

    def check(self, received: bytes, forced: Protocol | None) -> Verdict | None:
        """A warning (once per silence) or the failure, given the bytes since the last sample."""
        if self._failed:
            return None
        silent = self.settings.clock() - self._since
        if silent >= self.settings.fail_after_s:
            self._failed = True
            kind = classify(received, forced)
            return Verdict(
                True,
                kind,
                f"no valid scalpel data from {self.port} for {self.settings.fail_after_s:g} s "
                f"(received {_WHAT[kind]}); the session stopped. Check the cable and pick the "
                "scalpel's port",
            )
        if silent >= self.settings.warn_after_s and not self._warned:
            self._warned = True
            kind = classify(received, forced)
            return Verdict(
                False,
                kind,
                f"no valid data from {self.port} for {self.settings.warn_after_s:g} s: received "
                f"{_WHAT[kind]}. Is this the scalpel's port, and is it plugged in?",
            )
        return None
