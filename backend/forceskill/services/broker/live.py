"""Live fan-out across server processes through Redis pub/sub.

Each process's :class:`~forceskill.services.ingest.live.LiveHub` delivers to its own browsers
and hands every message to a :class:`LivePublisher` (its relay), which publishes it from one
thread on the channel ``<prefix>:live:<trial_id>`` as a JSON envelope::

    {"v": 1, "origin": "<process id>", "n": 42, "trial_id": 7, "event": {...}}
    {"v": 1, "origin": "<process id>", "n": 43, "trial_id": 7,
     "samples": {"seq": [...], "t": [...], "force_n": [...], "stream": "<stream id>"}}

``n`` counts one origin's envelopes: a :class:`LiveSubscriber` (one thread per process) drops
its own origin's envelopes (its browsers already had them) and any envelope not newer than the
last one it saw from that origin, so a browser never receives a message twice or out of order.
The samples keep their stream's id and sequence numbers, so the hub passes each sample of a
stream on once even when the stream's analysis moves to another process. The subscriber
delivers the rest to the local hub, where each browser keeps its bounded queue and display
rate. Live data is not durable: during a broker outage envelopes are lost (counted and logged)
and ingest goes on; the database keeps every acknowledged sample.
"""

from __future__ import annotations

import json
import logging
import threading
import time
import uuid
from collections import OrderedDict, deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import redis

from forceskill.services.ingest.live import LiveHub, Message

logger = logging.getLogger(__name__)

ENVELOPE_VERSION = 1
MAX_ENVELOPE_BYTES = 512 * 1024
"""Largest envelope published or accepted (an incision event with its 400-point cut is ~10 kB)."""
SAMPLES_PER_ENVELOPE = 1000
"""Samples per envelope; a larger piece (a bridge batch holds up to 10,000) is split."""
MAX_TRIAL_ID = 2**31 - 1
MAX_STREAM_ID_CHARS = 64
PUBLISH_BATCH = 200
"""Envelopes sent in one Redis round trip."""
REMEMBERED_ORIGINS = 1024
"""Processes whose last envelope number a subscriber keeps (least recently heard dropped)."""
PRESENCE_BEAT_S = 5.0
"""How often a process reports the trials its browsers watch (:class:`ViewerPresence`)."""
PRESENCE_BEATS_KEPT = 3
"""Beats a report counts for: a process that stopped reporting has no viewers after them."""


def live_channel(prefix: str, trial_id: int) -> str:
    """The Redis channel of one trial's live messages."""
    return f"{prefix}:live:{trial_id}"


def live_pattern(prefix: str) -> str:
    """The pattern of every trial's channel (the prefix holds no glob characters)."""
    return f"{prefix}:live:*"


def viewers_key(prefix: str, trial_id: int) -> str:
    """The Redis sorted set of the processes watching a trial (member: origin, score: time)."""
    return f"{prefix}:viewers:{trial_id}"


def new_origin() -> str:
    """A process's origin id: unique per process start."""
    return uuid.uuid4().hex


@dataclass(frozen=True, slots=True)
class Envelope:
    """One decoded live envelope: who sent it, its number, the trial and an event or samples."""

    origin: str
    n: int
    trial_id: int
    event: Message | None
    samples: tuple[list[int], list[float], list[float]] | None
    stream: str | None = None


def encode_envelope(origin: str, n: int, trial_id: int, body: dict[str, Any]) -> bytes | None:
    """The envelope's strict JSON, or None when it holds a non-finite number or is too large."""
    try:
        text = json.dumps(
            {"v": ENVELOPE_VERSION, "origin": origin, "n": n, "trial_id": trial_id, **body},
            allow_nan=False,
            separators=(",", ":"),
        )
    except (TypeError, ValueError):
        return None
    payload = text.encode()
    return payload if len(payload) <= MAX_ENVELOPE_BYTES else None


def _numbers(value: object, kind: type | tuple[type, ...]) -> bool:
    """Whether ``value`` is a list of ``kind`` (booleans excluded)."""
    return isinstance(value, list) and all(
        isinstance(v, kind) and not isinstance(v, bool) for v in value
    )


def decode_envelope(payload: bytes) -> Envelope | None:
    """The envelope in ``payload``, or None for anything malformed, oversized or unknown."""
    if len(payload) > MAX_ENVELOPE_BYTES:
        return None
    try:
        data = json.loads(payload)
    except ValueError:
        return None
    if not isinstance(data, dict) or data.get("v") != ENVELOPE_VERSION:
        return None
    origin, n, trial_id = data.get("origin"), data.get("n"), data.get("trial_id")
    if not (isinstance(origin, str) and 0 < len(origin) <= 64):
        return None
    if not (type(n) is int and n > 0 and type(trial_id) is int and 1 <= trial_id <= MAX_TRIAL_ID):
        return None
    event, samples = data.get("event"), data.get("samples")
    if isinstance(event, dict) and isinstance(event.get("type"), str):
        return Envelope(origin, n, trial_id, event, None)
    if isinstance(samples, dict):
        seq, t, force = samples.get("seq"), samples.get("t"), samples.get("force_n")
        stream = samples.get("stream")
        if (
            _numbers(seq, int)
            and _numbers(t, (int, float))
            and _numbers(force, (int, float))
            and 0 < len(seq) == len(t) == len(force) <= SAMPLES_PER_ENVELOPE
            and (stream is None or (isinstance(stream, str) and len(stream) <= MAX_STREAM_ID_CHARS))
        ):
            return Envelope(origin, n, trial_id, None, (seq, t, force), stream)
    return None


def merge_samples(bodies: list[tuple[int, dict[str, Any]]]) -> list[tuple[int, dict[str, Any]]]:
    """``bodies`` with each run of consecutive samples of one trial and stream joined into
    envelopes of at most ``SAMPLES_PER_ENVELOPE``: what queued while Redis answered goes out
    as a few envelopes, so a 1 kHz stream costs Redis and every subscriber a few messages a
    round trip, not one per reader chunk. Order is kept (events split the runs)."""
    merged: list[tuple[int, dict[str, Any]]] = []
    for trial_id, body in bodies:
        piece = body.get("samples")
        last = merged[-1] if merged else None
        if piece is not None and last is not None and last[0] == trial_id and "samples" in last[1]:
            into = last[1]["samples"]
            fits = len(into["seq"]) + len(piece["seq"]) <= SAMPLES_PER_ENVELOPE
            if fits and into.get("stream") == piece.get("stream"):
                for key in ("seq", "t", "force_n"):
                    into[key] = [*into[key], *piece[key]]
                continue
        merged.append((trial_id, body))
    return merged


class LivePublisher:
    """A hub's relay to Redis: a bounded queue (oldest dropped) drained by one thread.

    ``send`` and ``send_samples`` are called from ingest threads and never block or raise,
    whatever Redis does; ``dropped`` counts envelopes pushed out of a full queue, ``lost`` those
    a Redis error swallowed, ``unsendable`` those too large or holding non-finite numbers.
    """

    def __init__(
        self, client: redis.Redis, prefix: str, origin: str, *, queue_size: int = 10_000
    ) -> None:
        self.client = client
        self.prefix = prefix
        self.origin = origin
        self.dropped = 0
        self.lost = 0
        self.unsendable = 0
        self.sent = 0
        self._n = 0
        self._queue: deque[tuple[int, dict[str, Any]]] = deque(maxlen=queue_size)
        self._ready = threading.Condition()
        self._closed = False
        self._outage = False
        self._thread = threading.Thread(target=self._run, name="live-publisher", daemon=True)

    def start(self) -> None:
        """Start the publishing thread (messages sent before wait in the queue)."""
        self._thread.start()

    def close(self, timeout: float = 5.0) -> None:
        """Publish what is queued (up to ``timeout``), then stop."""
        with self._ready:
            self._closed = True
            self._ready.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def send(self, trial_id: int, message: Message) -> None:
        """Queue an event for the other processes."""
        self._enqueue(trial_id, {"event": message})

    def send_samples(
        self,
        trial_id: int,
        seq: Sequence[int],
        t: Sequence[float],
        force_n: Sequence[float],
        stream: str | None = None,
    ) -> None:
        """Queue samples for the other processes, split into envelopes of bounded size."""
        named = {} if stream is None else {"stream": stream}
        for start in range(0, len(seq), SAMPLES_PER_ENVELOPE):
            end = start + SAMPLES_PER_ENVELOPE
            piece = {"seq": list(seq[start:end]), "t": list(t[start:end]), **named}
            self._enqueue(trial_id, {"samples": {**piece, "force_n": list(force_n[start:end])}})

    def _enqueue(self, trial_id: int, body: dict[str, Any]) -> None:
        """Queue one envelope body, dropping the oldest when the queue is full."""
        with self._ready:
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1
            self._queue.append((trial_id, body))
            self._ready.notify()

    def _take(self) -> list[tuple[int, dict[str, Any]]] | None:
        """The next bodies to publish (waits for some); None once closed and drained."""
        with self._ready:
            while not self._queue and not self._closed:
                self._ready.wait()
            if not self._queue:
                return None
            taken = [self._queue.popleft() for _ in range(min(PUBLISH_BATCH, len(self._queue)))]
        return merge_samples(taken)

    def _run(self) -> None:
        """Publish queued envelopes in pipelined batches until closed."""
        while (batch := self._take()) is not None:
            pipe = self.client.pipeline(transaction=False)
            for trial_id, body in batch:
                self._n += 1
                payload = encode_envelope(self.origin, self._n, trial_id, body)
                if payload is None:
                    self.unsendable += 1
                    logger.warning("trial %d: a live message too large or not finite", trial_id)
                    continue
                pipe.publish(live_channel(self.prefix, trial_id), payload)
            try:
                pipe.execute()
            except redis.RedisError as exc:
                self.lost += len(batch)
                if not self._outage:
                    logger.warning("live fan-out: Redis unavailable (%s); live data lost", exc)
                self._outage = True
                continue
            self.sent += len(batch)
            if self._outage:
                logger.info("live fan-out: Redis reachable again")
            self._outage = False


class LiveSubscriber:
    """One process's reader of every trial's channel, delivering others' envelopes to its hub.

    It subscribes to the pattern ``<prefix>:live:*`` on one thread and reconnects with back-off
    (0.5 s doubling to 15 s) after a Redis error; ``ready`` is set once Redis has confirmed the
    subscription, and cleared while it is lost. Envelopes for trials nobody here watches are
    read and dropped by the hub.
    """

    def __init__(
        self,
        client: redis.Redis,
        prefix: str,
        origin: str,
        hub: LiveHub,
        presence: ViewerPresence | None = None,
    ) -> None:
        self.client = client
        self.prefix = prefix
        self.origin = origin
        self.hub = hub
        self.presence = presence
        self._beaten = 0.0
        self.ready = threading.Event()
        self.delivered = 0
        self.refused = 0
        self._last: OrderedDict[str, int] = OrderedDict()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="live-subscriber", daemon=True)

    def start(self) -> None:
        """Start the subscriber thread."""
        self._thread.start()

    def close(self, timeout: float = 5.0) -> None:
        """Stop reading (within about half a second)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _run(self) -> None:
        """Subscribe and deliver until closed, resubscribing after Redis errors."""
        wait = 0.5
        while not self._stop.is_set():
            pubsub = self.client.pubsub()
            try:
                pubsub.psubscribe(live_pattern(self.prefix))
                while not self._stop.is_set():
                    self._beat()
                    message = pubsub.get_message(timeout=0.5)
                    if message is None:
                        continue
                    if message["type"] == "pmessage":
                        self.receive(message["data"])
                    elif message["type"] == "psubscribe":  # Redis confirmed the subscription
                        self.ready.set()
                        wait = 0.5
            except redis.RedisError as exc:
                self.ready.clear()
                logger.warning("live fan-out: subscriber lost Redis (%s); retrying", exc)
                self._stop.wait(wait)
                wait = min(15.0, wait * 2)
            finally:
                pubsub.close()
        self.ready.clear()

    def _beat(self) -> None:
        """Report this process's watched trials every ``PRESENCE_BEAT_S`` (raises RedisError)."""
        now = time.monotonic()
        if self.presence is None or now - self._beaten < PRESENCE_BEAT_S:
            return
        self._beaten = now
        self.presence.beat(self.hub.watched_trials())

    def receive(self, payload: bytes) -> None:
        """Deliver one envelope to the local hub unless it is ours, old, or malformed."""
        envelope = decode_envelope(payload)
        if envelope is None:
            self.refused += 1
            return
        if envelope.origin == self.origin or not self._is_new(envelope):
            return
        if envelope.event is not None:
            self.hub.deliver(envelope.trial_id, envelope.event)
        elif envelope.samples is not None:
            self.hub.deliver_samples(envelope.trial_id, *envelope.samples, envelope.stream)
        self.delivered += 1

    def _is_new(self, envelope: Envelope) -> bool:
        """Whether ``envelope`` is newer than the last seen from its origin (and remember it)."""
        last = self._last.pop(envelope.origin, 0)
        self._last[envelope.origin] = max(last, envelope.n)
        while len(self._last) > REMEMBERED_ORIGINS:
            self._last.popitem(last=False)
        return envelope.n > last


class ViewerPresence:
    """Which trials have live viewers in which process, through Redis (the hub's presence).

    Each process's subscriber thread calls :meth:`beat` every ``PRESENCE_BEAT_S`` with the
    trials its browsers watch: the process's origin is stored in the trial's sorted set with
    its wall-clock time as the score. A viewer elsewhere is one reported within the last
    ``PRESENCE_BEATS_KEPT`` beats by another origin (so machines' clocks must agree within a
    few seconds); a set nobody reports to expires. When Redis cannot be asked, every trial
    counts as watched: a session is never stopped as abandoned because the broker is down.
    """

    def __init__(self, client: redis.Redis, prefix: str, origin: str) -> None:
        self.client = client
        self.prefix = prefix
        self.origin = origin
        self._unreachable = False

    @property
    def window_s(self) -> float:
        """How long a report counts."""
        return PRESENCE_BEAT_S * PRESENCE_BEATS_KEPT

    def beat(self, trial_ids: Sequence[int]) -> None:
        """Report that this process's browsers watch ``trial_ids`` now (raises RedisError)."""
        if not trial_ids:
            return
        now = time.time()
        pipe = self.client.pipeline(transaction=False)
        for trial_id in trial_ids:
            key = viewers_key(self.prefix, trial_id)
            pipe.zadd(key, {self.origin: now})
            pipe.zremrangebyscore(key, "-inf", now - self.window_s)
            pipe.expire(key, int(self.window_s) + 1)
        pipe.execute()

    def watched_elsewhere(self, trial_id: int) -> bool:
        """Whether another process reported a viewer of the trial within the window."""
        key = viewers_key(self.prefix, trial_id)
        try:
            origins = self.client.zrangebyscore(key, time.time() - self.window_s, "+inf")
        except redis.RedisError as exc:
            if not self._unreachable:
                logger.warning(
                    "viewer presence: Redis unavailable (%s); trials count as watched", exc
                )
            self._unreachable = True
            return True
        self._unreachable = False
        names = (o.decode() if isinstance(o, bytes) else o for o in origins)
        return any(name != self.origin for name in names)
