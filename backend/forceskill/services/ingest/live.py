"""Per-trial broadcast of live ingest to browsers, through one bounded queue per client.

Ingest threads (serial readers, bridge batches) call :meth:`LiveHub.publish` and
:meth:`LiveHub.publish_samples` from any thread; each subscriber lives on the event loop of
its WebSocket and receives:

* ``samples`` messages at display rate (``server_time_s``: when the newest of them reached the
  hub, by the server's wall clock, read by the live page's video sync): at most
  ``message_rate_hz`` a second on average (200: a sample waits at most 5 ms for its message;
  a token bucket of ``burst`` messages absorbs arrival jitter, so a 30 Hz stream goes out
  sample by sample without waiting), each holding the samples since the previous one
  (decimated by a stride when there are more than ``max_samples_per_message``); a 1 kHz
  stream costs a browser 200 messages a second of about five samples (the live page draws
  once an animation frame whatever arrives);
* every other event (incision, warning, gap, ...) as it happens, after the samples that
  precede it; ``trial_complete`` once the trial is stored complete, so a page reading the
  trial on it finds it so.

A subscriber's queue holds at most ``queue_size`` messages; when a client stops reading, the
oldest message is dropped (and counted) instead of waiting, so a stalled tab never slows ingest
or other clients and memory stays bounded.

Ingest threads hand messages to a subscriber's event loop through its inbox: one wake-up of
the loop (``call_soon_threadsafe``) takes everything that arrived meanwhile, in order, so a
1 kHz stream does not wake the loop a thousand times a second once it is busy.

A hub delivers to the subscribers of its own process. Given a :class:`LiveRelay` (the broker's
publisher, :mod:`forceskill.services.broker`), ``publish`` and ``publish_samples`` also hand
every message to it for the other processes, whose subscriber threads call ``deliver`` and
``deliver_samples`` (local only, so nothing reaches a browser twice).
"""

from __future__ import annotations

import asyncio
import logging
import math
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

logger = logging.getLogger(__name__)

Message = dict[str, Any]

MAX_STREAMS_PER_CLIENT = 64
"""Streams whose newest sequence number a subscription remembers (least recent forgotten)."""

INCISION_KEYS_WITHOUT_FORCE = frozenset(
    {"type", "trial_id", "index", "side", "excision", "onset_seq", "end_seq", "truncated"}
)
"""What a withheld socket keeps of an ``incision`` event: where it is, no force and no time."""


def without_force(message: Message) -> Message:
    """A message as a socket that withholds force sends it (feedback schedules ``none`` and
    ``summary`` for a trainee): ``samples`` become ``streaming`` (how many arrived and the last
    sequence number, so the page knows the scalpel streams), an ``incision`` keeps only where it
    is, a ``warning`` loses its ``value``; every other message passes unchanged."""
    kind = message["type"]
    if kind == "samples":
        seq = message["seq"]
        return {
            "type": "streaming",
            "trial_id": message["trial_id"],
            "count": len(seq),
            "last_seq": seq[-1] if seq else None,
            "dropped": message.get("dropped", 0),
            "server_time_s": message.get("server_time_s"),
        }
    if kind == "incision":
        return {k: v for k, v in message.items() if k in INCISION_KEYS_WITHOUT_FORCE}
    if kind == "warning":
        return {k: v for k, v in message.items() if k != "value"}
    return message


SWITCH_INTERVAL_S = 0.001
"""The server's thread switch interval (Python's: 5 ms); see :func:`favour_live_threads`."""


def favour_live_threads() -> None:
    """Let a thread that is woken (a serial reader by its port, the event loop by the hub)
    take the GIL from a busy one within 1 ms instead of 5: each handoff on the live path
    (reader -> event loop -> socket, bridge worker -> event loop) can otherwise wait that long
    behind a committer or a request serialising JSON. Called once by ``forceskill serve``."""
    sys.setswitchinterval(SWITCH_INTERVAL_S)


class LiveSettingsError(ValueError):
    """Live hub settings out of range."""


class LiveRelay(Protocol):
    """Where a hub sends what it publishes for other processes (it must never block)."""

    def send(self, trial_id: int, message: Message) -> None:
        """Pass an event on."""

    def send_samples(
        self,
        trial_id: int,
        seq: Sequence[int],
        t: Sequence[float],
        force_n: Sequence[float],
        stream: str | None,
    ) -> None:
        """Pass samples (of ``stream``, when known) on."""


@dataclass(slots=True)
class _SampleBuffer:
    """Samples waiting for the next display-rate message (bounded by ``limit``)."""

    limit: int
    seq: list[int] = field(default_factory=list)
    t: list[float] = field(default_factory=list)
    force_n: list[float] = field(default_factory=list)
    skipped: int = 0
    arrived_s: float = 0.0
    """Server wall-clock time (epoch s) the newest sample reached this hub (video sync)."""

    def extend(self, seq: Sequence[int], t: Sequence[float], force_n: Sequence[float]) -> None:
        self.arrived_s = time.time()
        self.seq.extend(seq)
        self.t.extend(t)
        self.force_n.extend(force_n)
        excess = len(self.seq) - self.limit
        if excess > 0:
            del self.seq[:excess], self.t[:excess], self.force_n[:excess]
            self.skipped += excess

    def take(self, trial_id: int, max_samples: int) -> Message:
        """The samples message; keeps at most ``max_samples`` by a stride ending at the last."""
        n = len(self.seq)
        stride = max(1, math.ceil(n / max_samples))
        picks = range(n - 1 - ((n - 1) // stride) * stride, n, stride)
        message: Message = {
            "type": "samples",
            "trial_id": trial_id,
            "seq": [self.seq[i] for i in picks],
            "t": [self.t[i] for i in picks],
            "force_n": [self.force_n[i] for i in picks],
            "stride": stride,
            "skipped": self.skipped,
            "server_time_s": self.arrived_s,
        }
        self.seq, self.t, self.force_n, self.skipped = [], [], [], 0
        return message


class Subscription:
    """One client's view of one trial: a bounded queue filled on the client's event loop."""

    def __init__(self, hub: LiveHub, trial_id: int, loop: asyncio.AbstractEventLoop) -> None:
        self.hub = hub
        self.trial_id = trial_id
        self.loop = loop
        self.queue: asyncio.Queue[Message] = asyncio.Queue(maxsize=hub.queue_size)
        self.dropped = 0
        self.closed = False
        self._buffer = _SampleBuffer(limit=hub.max_buffered_samples)
        self._tokens = float(hub.burst)
        self._refilled = time.monotonic()
        self._timer: asyncio.TimerHandle | None = None
        self._newest: OrderedDict[str, int] = OrderedDict()
        self._inbox: list[tuple[Any, tuple[Any, ...]]] = []
        self._inbox_lock = threading.Lock()
        self._woken = False
        self.withhold_force = False
        """Set before the first :meth:`get`: every message then leaves :func:`without_force`
        (applied on the way out, so nothing queued earlier escapes it)."""

    async def get(self) -> Message:
        """The next message (waits)."""
        message = await self.queue.get()
        return without_force(message) if self.withhold_force else message

    def _post(self, method: Any, args: tuple[Any, ...]) -> None:
        """From another thread: queue ``method(*args)`` for the loop, waking it only if no
        wake-up is pending (that one takes this call too, after the earlier ones).

        Raises
        ------
        RuntimeError
            The loop has closed.
        """
        with self._inbox_lock:
            self._inbox.append((method, args))
            if self._woken:
                return
            self._woken = True
        try:
            self.loop.call_soon_threadsafe(self._take_inbox)
        except RuntimeError:
            with self._inbox_lock:
                self._woken = False
            raise

    # everything below runs on self.loop

    def _take_inbox(self) -> None:
        with self._inbox_lock:
            calls, self._inbox, self._woken = self._inbox, [], False
        for method, args in calls:
            method(*args)

    def _put(self, message: Message) -> None:
        if self.closed:
            return
        if self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
            if self.dropped == 1 or self.dropped % 1000 == 0:
                logger.info(
                    "live client of trial %d is slow: %d dropped", self.trial_id, self.dropped
                )
        message = dict(message, dropped=self.dropped) if message["type"] == "samples" else message
        self.queue.put_nowait(message)

    def _offer_samples(
        self,
        seq: Sequence[int],
        t: Sequence[float],
        force_n: Sequence[float],
        stream: str | None = None,
    ) -> None:
        if stream is not None:
            seq, t, force_n = self._unseen(stream, seq, t, force_n)
            if not seq:
                return
        self._buffer.extend(seq, t, force_n)
        if self._timer is not None:
            return
        now = time.monotonic()
        rate = self.hub.message_rate_hz
        tokens = min(self.hub.burst, self._tokens + (now - self._refilled) * rate)
        if tokens >= 1.0:
            self._flush()
        else:
            self._timer = self.loop.call_later((1.0 - tokens) / rate, self._flush)

    def _unseen(
        self, stream: str, seq: Sequence[int], t: Sequence[float], force_n: Sequence[float]
    ) -> tuple[Sequence[int], Sequence[float], Sequence[float]]:
        """The samples newer than the newest of ``stream`` already passed on: when a stream's
        analysis moves to another process, the new holder may repeat what the old one sent."""
        newest = self._newest.pop(stream, -1)
        keep = [i for i, s in enumerate(seq) if s > newest]
        self._newest[stream] = seq[keep[-1]] if keep else newest
        while len(self._newest) > MAX_STREAMS_PER_CLIENT:
            self._newest.popitem(last=False)
        if len(keep) == len(seq):
            return seq, t, force_n
        return [seq[i] for i in keep], [t[i] for i in keep], [force_n[i] for i in keep]

    def _offer(self, message: Message) -> None:
        self._flush()
        self._put(message)

    def _flush(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if not self._buffer.seq:
            return
        now = time.monotonic()
        rate = self.hub.message_rate_hz
        self._tokens = min(self.hub.burst, self._tokens + (now - self._refilled) * rate) - 1.0
        self._refilled = now
        self._put(self._buffer.take(self.trial_id, self.hub.max_samples_per_message))

    def _close(self) -> None:
        self.closed = True
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None


class ViewerPresence(Protocol):
    """Whether a trial has live viewers on other server processes (the broker's presence)."""

    def watched_elsewhere(self, trial_id: int) -> bool:
        """True if another process reported a viewer of the trial recently."""


class LiveHub:
    """Fan-out of one trial's live events to its subscribers (see the module docstring).

    Parameters
    ----------
    queue_size : int
        Messages held per client before the oldest is dropped.
    message_rate_hz : float
        Most ``samples`` messages per second and client, on average (display rate).
    burst : int
        Messages that may go out back to back (absorbs jitter of the arriving samples).
    max_samples_per_message : int
        Samples per message beyond which they are decimated by a stride.
    max_buffered_samples : int
        Samples held per client between two messages (older ones are skipped, counted).
    relay : LiveRelay or None
        Also receives everything published here, for the other processes (None: embedded).
    presence : ViewerPresence or None
        Tells whether other processes have viewers of a trial (None: embedded, only here).
    """

    def __init__(
        self,
        *,
        queue_size: int = 256,
        message_rate_hz: float = 200.0,
        burst: int = 3,
        max_samples_per_message: int = 100,
        max_buffered_samples: int = 20_000,
        relay: LiveRelay | None = None,
        presence: ViewerPresence | None = None,
    ) -> None:
        if min(queue_size, burst, max_samples_per_message, max_buffered_samples) < 1:
            raise LiveSettingsError("queue_size, burst and the sample limits must be at least 1")
        if not 0 < message_rate_hz <= 1000:
            raise LiveSettingsError(f"message_rate_hz must be in (0, 1000], got {message_rate_hz}")
        self.queue_size = queue_size
        self.message_rate_hz = message_rate_hz
        self.burst = burst
        self.max_samples_per_message = max_samples_per_message
        self.max_buffered_samples = max_buffered_samples
        self.relay = relay
        self.presence = presence
        self._lock = threading.Lock()
        self._subscribers: dict[int, tuple[Subscription, ...]] = {}

    def subscribe(self, trial_id: int) -> Subscription:
        """A new subscription on the running event loop (call from a coroutine)."""
        subscription = Subscription(self, trial_id, asyncio.get_running_loop())
        with self._lock:
            self._subscribers[trial_id] = (*self._subscribers.get(trial_id, ()), subscription)
        return subscription

    def unsubscribe(self, subscription: Subscription) -> None:
        """Stop delivering to ``subscription`` (idempotent)."""
        with self._lock:
            rest = tuple(
                s for s in self._subscribers.get(subscription.trial_id, ()) if s is not subscription
            )
            if rest:
                self._subscribers[subscription.trial_id] = rest
            else:
                self._subscribers.pop(subscription.trial_id, None)
        subscription._close()

    def subscribers(self, trial_id: int) -> tuple[Subscription, ...]:
        """Current subscriptions of a trial."""
        with self._lock:
            return self._subscribers.get(trial_id, ())

    def watched_trials(self) -> list[int]:
        """The trials with a subscriber in this process."""
        with self._lock:
            return list(self._subscribers)

    def watched(self, trial_id: int) -> bool:
        """Whether anyone watches the trial live: here, or (with a presence) elsewhere."""
        if self.subscribers(trial_id):
            return True
        return self.presence is not None and self.presence.watched_elsewhere(trial_id)

    def publish(self, trial_id: int, message: Message) -> None:
        """Send an event to every subscriber of the trial, here and through the relay."""
        self.deliver(trial_id, message)
        if self.relay is not None:
            self.relay.send(trial_id, message)

    def publish_samples(
        self,
        trial_id: int,
        seq: Sequence[int],
        t: Sequence[float],
        force_n: Sequence[float],
        stream: str | None = None,
    ) -> None:
        """Offer samples (sequence numbers, device time in s, force in N), here and relayed.

        Given the ``stream`` they belong to, each subscriber passes on only samples newer than
        that stream's newest it has passed on, so none reaches a browser twice.
        """
        if not seq:
            return
        self.deliver_samples(trial_id, seq, t, force_n, stream)
        if self.relay is not None:
            self.relay.send_samples(trial_id, seq, t, force_n, stream)

    def deliver(self, trial_id: int, message: Message) -> None:
        """Send an event to this process's subscribers of the trial (thread-safe, never blocks)."""
        for subscription in self.subscribers(trial_id):
            self._call(subscription, subscription._offer, message)

    def deliver_samples(
        self,
        trial_id: int,
        seq: Sequence[int],
        t: Sequence[float],
        force_n: Sequence[float],
        stream: str | None = None,
    ) -> None:
        """Offer samples to this process's subscribers of the trial at display rate."""
        if not seq:
            return
        for subscription in self.subscribers(trial_id):
            self._call(subscription, subscription._offer_samples, seq, t, force_n, stream)

    def _call(self, subscription: Subscription, method: Any, *args: Any) -> None:
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is subscription.loop:
            method(*args)
            return
        try:
            subscription._post(method, args)
        except RuntimeError:  # the client's loop has closed
            self.unsubscribe(subscription)
