"""One writer at a time per SQLite database file within this process, woken in turn.

SQLite lets one connection write at a time, and connections waiting for its lock poll for it
(the busy timeout, 15 s): under load, with dozens of request threads, an unlucky writer can miss
every free moment and fail with "database is locked". So a write transaction of this process
first queues on a lock of its database (no polling; each waiter wakes when the previous writer
commits or rolls back) and only then sends ``BEGIN IMMEDIATE``, which waits just for other
processes. Read transactions never take it. A request takes its `Turn` before its work enters
the request threadpool: a writer blocked in a pool thread while the holder's request waited for
a free pool thread would deadlock (40 blocked writers did, in the 50-client test).
"""

from __future__ import annotations

import sqlite3
import threading
from typing import Any

from sqlalchemy import Engine, event

WAIT_S = 300.0  # a writer's turn comes within this, or its request fails
_HELD = "forceskill_write_gate"
TURN = "forceskill_write_turn"
"""Execution option carrying a `Turn` taken before the transaction began."""
_GATES: dict[str, threading.Lock] = {}
_REGISTRY = threading.Lock()


def _gate(database: str) -> threading.Lock:
    """The one lock of `database` in this process."""
    with _REGISTRY:
        return _GATES.setdefault(database, threading.Lock())


class Turn:
    """A writer's turn taken before its transaction begins (by a request, off the threadpool
    its transaction will need); the transaction's connection then holds it until its end."""

    def __init__(self, database: str) -> None:
        self.gate: threading.Lock | None = _gate(database)
        if not self.gate.acquire(timeout=WAIT_S):
            raise sqlite3.OperationalError(
                f"database is locked: no turn to write in {WAIT_S:.0f} s"
            )

    def hand_to(self, connection: Any) -> bool:
        """Make `connection` the holder (released when its transaction ends); False if spent."""
        gate, self.gate = self.gate, None
        if gate is None:
            return False
        connection.info[_HELD] = gate
        return True

    def give_back(self) -> None:
        """Release the turn if no transaction took it (the request wrote nothing)."""
        gate, self.gate = self.gate, None
        if gate is not None:
            gate.release()


def acquire(connection: Any) -> None:
    """Wait for this connection's database to be free of this process's writers; hold it.

    A `Turn` in the connection's ``TURN`` execution option is used instead, if unspent.
    """
    turn = connection.get_execution_options().get(TURN)
    if turn is not None and turn.hand_to(connection):
        return
    gate = _gate(str(connection.engine.url.database))
    if not gate.acquire(timeout=WAIT_S):
        raise sqlite3.OperationalError(f"database is locked: no turn to write in {WAIT_S:.0f} s")
    connection.info[_HELD] = gate


def release(info: dict[str, Any]) -> None:
    """Let the next writer in, if the connection whose `info` this is holds the gate."""
    gate = info.pop(_HELD, None)
    if gate is not None:
        gate.release()


def install(engine: Engine) -> None:
    """Release the gate whenever a transaction of `engine` ends, or its connection goes back."""
    event.listen(engine, "commit", lambda connection: release(connection.info))
    event.listen(engine, "rollback", lambda connection: release(connection.info))
    event.listen(engine.pool, "checkin", lambda _dbapi, record: release(record.info))
