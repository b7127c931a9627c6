"""Engine and session factory for SQLite (embedded default) and PostgreSQL, same code for both.

SQLite runs in WAL mode with foreign keys on, a 15 s busy timeout and ``synchronous=FULL``: a
commit is fsynced to the WAL before it returns, so an acknowledged write survives a crash of the
process and of the machine (NORMAL would survive only a process crash). A unit of work that may
write (`transaction`) starts with ``BEGIN IMMEDIATE`` on SQLite: in WAL mode a deferred
transaction that reads and then writes fails at once ("database is locked") when another
connection committed in between, whereas an immediate one waits for the write lock (after its
turn among this process's writers, `write_gate`). A read
(`read_transaction`) starts with a deferred ``BEGIN``: a WAL reader reads its snapshot and never
waits for a writer; it may not write (`ReadOnlyViolation`, on both databases).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import ORMExecuteState, Session, sessionmaker

from forceskill.storage import write_gate

POOL_SIZE = 5
POOL_OVERFLOW = 45  # up to 50 connections: the 40 request threads and the background threads
# never queue for a connection (SQLAlchemy's default 5 + 10 made the 16th concurrent request wait
# 30 s for one, then fail)

READ_ONLY = "forceskill_read_only"
"""Session info / connection execution option marking a unit of work that only reads."""

SQLITE_PRAGMAS = (
    "PRAGMA journal_mode=WAL",
    "PRAGMA foreign_keys=ON",
    "PRAGMA busy_timeout=15000",
    "PRAGMA synchronous=FULL",
)


def normalise_url(url: str) -> str:
    """Map plain ``postgresql://`` URLs to the psycopg 3 driver that forceskill ships with."""
    parsed = make_url(url)
    if parsed.drivername in ("postgresql", "postgres"):
        parsed = parsed.set(drivername="postgresql+psycopg")
    return parsed.render_as_string(hide_password=False)


def _apply_sqlite_pragmas(dbapi_connection, _record) -> None:  # type: ignore[no-untyped-def]
    """Durability and concurrency pragmas on each new SQLite connection."""
    # Let SQLAlchemy, not the sqlite3 module, open transactions, so SAVEPOINT works.
    dbapi_connection.isolation_level = None
    cursor = dbapi_connection.cursor()
    for pragma in SQLITE_PRAGMAS:
        cursor.execute(pragma)
    cursor.close()


def _begin_sqlite(connection) -> None:  # type: ignore[no-untyped-def]
    """A deferred BEGIN for reads; a writer takes its turn (`write_gate`), then the lock."""
    if connection.get_execution_options().get(READ_ONLY, False):
        connection.exec_driver_sql("BEGIN")
        return
    write_gate.acquire(connection)
    try:
        connection.exec_driver_sql("BEGIN IMMEDIATE")
    except BaseException:
        write_gate.release(connection.info)
        raise


def make_engine(url: str) -> Engine:
    """Create an engine; SQLite files get their folder created and the durability pragmas."""
    url = normalise_url(url)
    parsed = make_url(url)
    pool = {"pool_size": POOL_SIZE, "max_overflow": POOL_OVERFLOW}
    if parsed.get_backend_name() == "sqlite":
        if parsed.database and parsed.database != ":memory:":
            Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
        else:
            pool = {}  # one in-memory database per connection: SQLAlchemy's own pool
        engine = create_engine(
            url, connect_args={"check_same_thread": False, "timeout": 15}, **pool
        )
        event.listen(engine, "connect", _apply_sqlite_pragmas)
        event.listen(engine, "begin", _begin_sqlite)
        write_gate.install(engine)
        return engine
    return create_engine(url, pool_pre_ping=True, **pool)


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    """Sessions that keep loaded attributes after commit (responses are built after it)."""
    return sessionmaker(bind=engine, expire_on_commit=False)


@contextmanager
def transaction(
    factory: sessionmaker[Session], execution_options: dict[str, Any] | None = None
) -> Iterator[Session]:
    """One unit of work: commit on success, roll back on any error."""
    session = factory(execution_options=execution_options) if execution_options else factory()
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


class ReadOnlyViolation(RuntimeError):
    """A read transaction tried to write: a bug in the code path, never the client's fault."""


@event.listens_for(Session, "before_flush")
def _refuse_read_only_flush(session: Session, _context, _instances) -> None:  # type: ignore[no-untyped-def]
    """Refuse to flush changes of a read transaction."""
    if session.info.get(READ_ONLY) and (session.new or session.dirty or session.deleted):
        changed = sorted(
            {type(o).__name__ for o in [*session.new, *session.dirty, *session.deleted]}
        )
        raise ReadOnlyViolation(f"a read transaction tried to write {changed}")


@event.listens_for(Session, "do_orm_execute")
def _refuse_read_only_dml(state: ORMExecuteState) -> None:
    """Refuse INSERT/UPDATE/DELETE statements in a read transaction."""
    if state.session.info.get(READ_ONLY) and (
        state.is_insert or state.is_update or state.is_delete
    ):
        raise ReadOnlyViolation(f"a read transaction tried to run {state.statement}")


@contextmanager
def read_transaction(factory: sessionmaker[Session]) -> Iterator[Session]:
    """A unit of work that only reads: a deferred BEGIN on SQLite (never waits for a writer),
    any write refused with `ReadOnlyViolation`; closing ends it (loaded rows stay readable)."""
    session = factory(execution_options={READ_ONLY: True}, info={READ_ONLY: True})
    try:
        yield session
    finally:
        session.close()
