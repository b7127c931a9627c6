"""When each API token was last used, recorded outside the request's transaction.

A request only reads its credential; the use is written afterwards in a small transaction of its
own, at most once a minute per token and process, and a failure to write it (a busy database) is
logged, never the request's error. So a GET stays a read and never waits for a writer.
"""

from __future__ import annotations

import logging
import threading
import time
from datetime import timedelta

from sqlalchemy import or_, update
from sqlalchemy.orm import Session, sessionmaker

from forceskill.storage.base import utcnow
from forceskill.storage.engine import transaction
from forceskill.storage.models import ApiToken

log = logging.getLogger(__name__)

RECORD_EVERY_S = 60.0
CAPACITY = 10_000  # tokens remembered per process; past it the oldest are forgotten


class TokenUseRecorder:
    """Decides whether a token's use is due to be written, and writes it."""

    def __init__(self, every_s: float = RECORD_EVERY_S, capacity: int = CAPACITY) -> None:
        """Record a token at most once per `every_s`; remember at most `capacity` tokens."""
        self.every_s = every_s
        self.capacity = capacity
        self._recorded: dict[int, float] = {}
        self._lock = threading.Lock()

    def due(self, token_id: int) -> bool:
        """True (and remembered) when this process has not recorded the token's use for a minute."""
        now = time.monotonic()
        with self._lock:
            last = self._recorded.get(token_id)
            if last is not None and now - last < self.every_s:
                return False
            if len(self._recorded) >= self.capacity:
                self._forget_before(now - self.every_s)
            self._recorded[token_id] = now
            return True

    def _forget_before(self, moment: float) -> None:
        """Drop tokens recorded before `moment`, then the oldest while still at capacity."""
        self._recorded = {k: v for k, v in self._recorded.items() if v >= moment}
        while len(self._recorded) >= self.capacity:
            self._recorded.pop(next(iter(self._recorded)))

    def record(self, factory: sessionmaker[Session], token_id: int) -> None:
        """Set ``last_used_at`` unless another process did within the minute; never raises."""
        now = utcnow()
        try:
            with transaction(factory) as session:
                session.execute(
                    update(ApiToken)
                    .where(
                        ApiToken.id == token_id,
                        or_(
                            ApiToken.last_used_at.is_(None),
                            ApiToken.last_used_at < now - timedelta(seconds=self.every_s),
                        ),
                    )
                    .values(last_used_at=now)
                )
        except Exception:  # a busy or unreachable database must not fail anyone's request
            log.warning("could not record the use of API token %s", token_id, exc_info=True)
