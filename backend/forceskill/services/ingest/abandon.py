"""Abandoned serial sessions: a recording nobody watches or uses is stopped by the server.

A browser closed mid-trial leaves its serial session reading (an emulator, or a real scalpel
left plugged in, streams rest samples forever), so samples alone say nothing. A session is
*abandoned* once, for ``after_s`` seconds, it had no live viewer (a live socket of its trial
in this process, or in another one reported through the broker's presence:
:meth:`LiveHub.watched`) and no activity: no force beyond the rest band (the segmenter's onset
threshold, which every incision crosses; a tare comes from a page that watches). It is then
stopped like a user's stop (its samples and incisions kept, its port closed, its emulator
process ended, the trial left ``recording`` to resume or discard), with the reason in the
stream's ``error`` and an audit row by the system (no user), written before the stop so that
a stream seen stopped already has its audit row. One thread per registry looks every
``check_s``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Protocol

from sqlalchemy.orm import Session, sessionmaker

from forceskill.services.accounts import audit
from forceskill.services.ingest.live import LiveHub
from forceskill.storage.engine import transaction

logger = logging.getLogger(__name__)


class Watched(Protocol):
    """What the watch needs of a running serial session (:class:`SerialIngest`)."""

    @property
    def stream_pk(self) -> int: ...

    @property
    def trial_id(self) -> int: ...

    @property
    def last_active(self) -> float:
        """Monotonic time of the last activity (start, force beyond rest, a viewer)."""

    def touch(self) -> None:
        """Note activity now (a viewer is there)."""

    def stop(self, timeout: float = 5.0, reason: str | None = None) -> None:
        """Stop the session, recording ``reason``."""


def abandoned_reason(after_s: float) -> str:
    """The words stored with (and shown for) a session the server stopped."""
    return (
        f"stopped by the server: no live viewer and no cutting for {after_s:g} s; the samples "
        "are kept, resume or discard the trial"
    )


class AbandonWatch:
    """Stop running serial sessions left without viewer and activity (module docstring).

    Parameters
    ----------
    sessions : callable
        The running serial sessions now.
    hub : LiveHub
        Who watches which trial.
    session_factory : sessionmaker
        For the audit row of each stop.
    after_s : float
        Seconds without viewer and activity after which a session is stopped (> 0).
    clock : callable
        Monotonic seconds (injectable for tests; the sessions' times use the same clock).
    """

    def __init__(
        self,
        sessions: Callable[[], Sequence[Watched]],
        hub: LiveHub,
        session_factory: sessionmaker[Session],
        *,
        after_s: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not after_s > 0:
            raise ValueError("after_s must be positive")
        self.sessions = sessions
        self.hub = hub
        self.session_factory = session_factory
        self.after_s = after_s
        self.check_s = min(5.0, after_s / 5)
        self.clock = clock
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Start the watching thread (idempotent)."""
        with self._lock:
            if self._thread is None and not self._stop.is_set():
                self._thread = threading.Thread(
                    target=self._run, name="ingest-abandon-watch", daemon=True
                )
                self._thread.start()

    def close(self, timeout: float = 5.0) -> None:
        """Stop watching (sessions stopped meanwhile are unaffected)."""
        self._stop.set()
        with self._lock:
            thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)

    def _run(self) -> None:
        while not self._stop.wait(self.check_s):
            try:
                self.check_once()
            except Exception:
                logger.exception("looking for abandoned ingest sessions failed; retrying")

    def check_once(self) -> list[int]:
        """Stop every session abandoned now; returns their stream ids (pk)."""
        stopped = []
        for ingest in self.sessions():
            if self.hub.watched(ingest.trial_id):
                ingest.touch()
                continue
            quiet_s = self.clock() - ingest.last_active
            if quiet_s < self.after_s:
                continue
            logger.info(
                "ingest session %d (trial %d): no viewer and no activity for %.0f s; stopping it",
                ingest.stream_pk,
                ingest.trial_id,
                quiet_s,
            )
            self._audit(ingest, quiet_s)  # first: whoever sees the stopped stream sees why
            ingest.stop(reason=abandoned_reason(self.after_s))
            stopped.append(ingest.stream_pk)
        return stopped

    def _audit(self, ingest: Watched, quiet_s: float) -> None:
        """The system's audit row of the stop (no user: nobody asked for it)."""
        try:
            with transaction(self.session_factory) as session:
                audit.record(
                    session,
                    None,
                    "stop",
                    "ingest_stream",
                    ingest.stream_pk,
                    trial=ingest.trial_id,
                    reason="abandoned",
                    quiet_s=round(quiet_s, 1),
                    setting="FORCESKILL_ABANDONED_AFTER_S",
                    after_s=self.after_s,
                )
        except Exception:
            logger.exception("could not audit the stop of ingest session %d", ingest.stream_pk)
