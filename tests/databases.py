"""Fresh migrated databases at the cost of a copy: the first one of each backend in a process is
migrated by Alembic (`forceskill.storage.migrate.upgrade`, the product's own path) and kept as a
template; every later one is a copy of it, a file copy on SQLite and ``CREATE DATABASE ...
TEMPLATE`` on PostgreSQL. The copy holds the same schema, rows and revision as a migration would
leave, and a test that mutates its copy leaves the template untouched.

Migrating costs seconds (dozens of DDL commits, each fsynced on SQLite with synchronous=FULL);
copying a file costs a millisecond. The tests of the migrations themselves keep migrating.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
import uuid
from pathlib import Path

from sqlalchemy.engine import make_url

from forceskill.storage.migrate import upgrade

_templates: dict[str, str] = {}  # backend -> the template's SQLite path or PostgreSQL name


def _sqlite_path(url: str) -> Path:
    database = make_url(url).database
    if not database or database == ":memory:":
        raise ValueError(f"a file database is needed, not {url!r}")
    return Path(database)


def _sqlite_template() -> Path:
    if "sqlite" not in _templates:
        folder = Path(tempfile.mkdtemp(prefix="forceskill-template-"))
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        path = folder / "template.db"
        upgrade(f"sqlite:///{path}")
        # every connection is closed (Alembic's NullPool): the WAL is folded into the file
        assert not Path(f"{path}-wal").exists(), "the template's WAL was not checkpointed"
        _templates["sqlite"] = str(path)
    return Path(_templates["sqlite"])


def _postgres_template(admin_url: str) -> str:
    import psycopg

    if "postgres" not in _templates:
        name = f"forceskill_template_{uuid.uuid4().hex[:10]}"
        with psycopg.connect(admin_url.replace("+psycopg", ""), autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        atexit.register(_drop_postgres, admin_url, name)
        upgrade(admin_url.rsplit("/", 1)[0] + f"/{name}")  # NullPool: no session stays on it
        _templates["postgres"] = name
    return _templates["postgres"]


def _drop_postgres(admin_url: str, name: str) -> None:
    import psycopg

    try:
        with psycopg.connect(admin_url.replace("+psycopg", ""), autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
    except psycopg.Error:
        pass  # the server went away first: nothing left to drop


def new_migrated_sqlite(url: str) -> None:
    """Make the SQLite file of ``url`` (which must not exist yet) a migrated database, as
    ``upgrade(url)`` would."""
    path = _sqlite_path(url)
    if path.exists():
        raise FileExistsError(f"{path} exists: only a new database is made from the template")
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(_sqlite_template(), path)


def new_migrated_postgres(admin_url: str, name: str) -> str:
    """Create the PostgreSQL database ``name`` migrated, as a copy of the template; its URL.

    ``admin_url`` is the SQLAlchemy URL of the server's maintenance database."""
    import psycopg

    template = _postgres_template(admin_url)
    with psycopg.connect(admin_url.replace("+psycopg", ""), autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}" TEMPLATE "{template}"')
    return admin_url.rsplit("/", 1)[0] + f"/{name}"
