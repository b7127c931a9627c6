"""The background sender: delivers the outbox to the LRS, each statement until acknowledged.

A statement is marked sent only after the LRS acknowledged it, in a transaction after the
request, so a crash between the two sends it again on restart; the LRS keeps one (PUT by id).
Failures wait an exponential back-off per statement. Looking for work is a read transaction
(a WAL reader on SQLite), so an idle sender never takes the write lock.
"""

from __future__ import annotations

import logging
import threading

from sqlalchemy.orm import Session, sessionmaker

from forceskill.services.xapi import outbox
from forceskill.services.xapi.client import put_statement
from forceskill.services.xapi.config import XapiConfig
from forceskill.storage.base import utcnow
from forceskill.storage.engine import read_transaction, transaction

log = logging.getLogger(__name__)
BATCH = 20
POLL_S = 1.0


def deliver_once(factory: sessionmaker[Session], config: XapiConfig) -> int:
    """Send every statement due now, one by one; returns how many the LRS acknowledged."""
    with read_transaction(factory) as session:
        candidates = outbox.ready_ids(session, utcnow(), BATCH)
    sent = 0
    for row_id in candidates:
        with transaction(factory) as session:
            statement = outbox.claim(session, row_id, utcnow(), config)
        if statement is None:
            continue
        delivery = put_statement(config, statement)
        with transaction(factory) as session:
            if delivery.outcome == "acknowledged":
                outbox.acknowledged(session, row_id)
                sent += 1
            elif delivery.outcome == "rejected":
                log.error("the LRS refused statement %s: %s", statement["id"], delivery.reason)
                outbox.rejected(session, row_id, delivery.reason)
            else:
                log.warning("statement %s not delivered: %s", statement["id"], delivery.reason)
                outbox.failed(session, row_id, delivery.reason, config)
    return sent


class XapiSender:
    """A thread of the server process sending the outbox while the server runs."""

    def __init__(self, factory: sessionmaker[Session], config: XapiConfig) -> None:
        self._factory, self._config = factory, config
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="xapi-sender", daemon=True)

    def start(self) -> None:
        """Start sending (what is pending from before, then what is written from now on)."""
        self._thread.start()

    def stop(self, timeout: float) -> None:
        """Stop after the statement being sent (at most ``timeout`` s); the rest stays pending."""
        self._stopping.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _loop(self) -> None:
        while not self._stopping.is_set():
            try:
                if deliver_once(self._factory, self._config) == BATCH:
                    continue  # more may be due at once
            except Exception:  # the database was unreachable: try again at the next poll
                log.exception("the xAPI sender failed to poll the outbox")
            self._stopping.wait(POLL_S)
