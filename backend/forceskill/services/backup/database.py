"""A consistent copy of the database while the server writes, and its restore.

SQLite: the online backup API copies every page in one step inside one read transaction, so
the copy is the database as of one commit; in WAL mode writers go on meanwhile. PostgreSQL:
``pg_dump`` (custom format) reads in one repeatable-read snapshot; ``pg_restore`` loads it.
"""

from __future__ import annotations

import shutil
import sqlite3
import subprocess
from pathlib import Path

from sqlalchemy import inspect
from sqlalchemy.engine import make_url
from sqlalchemy.exc import OperationalError

from forceskill.storage.engine import make_engine


class BackupError(Exception):
    """A backup or restore that cannot be done; the message says why and what to do."""


def kind_of(url: str) -> str:
    """``sqlite`` or ``postgresql``; other databases are not supported."""
    backend = make_url(url).get_backend_name()
    if backend not in ("sqlite", "postgresql"):
        raise BackupError(f"backups support SQLite and PostgreSQL, not {backend}")
    return backend


def sqlite_path(url: str) -> Path:
    """The file of an SQLite URL (an in-memory database cannot be backed up)."""
    database = make_url(url).database
    if not database or database == ":memory:":
        raise BackupError("an in-memory SQLite database has no file to back up")
    return Path(database)


def libpq_url(url: str) -> str:
    """The SQLAlchemy URL as libpq takes it (no ``+driver``), password included."""
    return make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)


def has_tables(url: str) -> bool:
    """Whether the database holds any table (a restore target must not, unless replaced)."""
    engine = make_engine(url)
    try:
        return bool(inspect(engine).get_table_names())
    except OperationalError as exc:
        raise BackupError(f"cannot open the target database: {exc.orig}") from None
    finally:
        engine.dispose()


def snapshot_sqlite(url: str, dest: Path) -> None:
    """Copy the SQLite database as of one commit into ``dest`` (the online backup API)."""
    source_path = sqlite_path(url)
    if not source_path.exists():
        raise BackupError(f"no SQLite database at {source_path}")
    source = sqlite3.connect(source_path)
    target = sqlite3.connect(dest)
    try:
        with target:
            source.backup(target)  # pages=-1: all pages in one step, one read transaction
    finally:
        target.close()
        source.close()


def restore_sqlite(src: Path, url: str) -> None:
    """Write the backed-up database ``src`` into the target's file, page by page in one
    transaction of the target (the backup API again: a half-written restore is rolled back)."""
    target_path = sqlite_path(url)
    target_path.parent.mkdir(parents=True, exist_ok=True)
    source = sqlite3.connect(f"file:{src}?mode=ro", uri=True)
    target = sqlite3.connect(target_path)
    try:
        source.backup(target)
    finally:
        target.close()
        source.close()


def _tool(name: str) -> str:
    found = shutil.which(name)
    if found is None:
        raise BackupError(
            f"{name} is not installed: a PostgreSQL backup needs the PostgreSQL client tools "
            "(Debian: apt-get install postgresql-client) at the server's major version or newer"
        )
    return found


def _run(command: list[str], what: str) -> None:
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    if result.returncode != 0:
        raise BackupError(f"{what} failed: {result.stderr.strip()[-2000:]}")


def dump_postgres(url: str, dest: Path) -> None:
    """``pg_dump --format=custom`` of the database into ``dest`` (one consistent snapshot)."""
    _run([_tool("pg_dump"), "--format=custom", "--no-owner", "--file", str(dest),
          "--dbname", libpq_url(url)], "pg_dump")  # fmt: skip


def restore_postgres(src: Path, url: str) -> None:
    """``pg_restore`` of a dump into the target database (which must exist), replacing what
    it holds of the dumped objects, in one transaction."""
    _run([_tool("pg_restore"), "--clean", "--if-exists", "--no-owner", "--single-transaction",
          "--exit-on-error", "--dbname", libpq_url(url), str(src)], "pg_restore")  # fmt: skip
