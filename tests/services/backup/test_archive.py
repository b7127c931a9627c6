"""The backup archive on its own: the media folder round trip, the refusals that keep a
restore from overwriting a site in use, and archives that are not forceskill backups."""

from __future__ import annotations

import io
import json
import tarfile

import pytest
from sqlalchemy import func, select
from tests import factories
from tests.databases import new_migrated_sqlite

from forceskill.services.backup.archive import create_backup, restore_backup
from forceskill.services.backup.database import BackupError
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.models import Trial


@pytest.fixture
def site(tmp_path):
    url = f"sqlite:///{tmp_path / 'site.db'}"
    new_migrated_sqlite(url)
    engine = make_engine(url)
    with make_session_factory(engine)() as session:
        factories.build_world(session)
        session.commit()
    engine.dispose()
    media = tmp_path / "media"
    (media / "videos").mkdir(parents=True)
    (media / "videos" / "trial-1.webm").write_bytes(b"\x1a\x45\xdf\xa3 not really a video")
    return url, media


def trials(url: str) -> int:
    engine = make_engine(url)
    with make_session_factory(engine)() as session:
        count = session.scalar(select(func.count()).select_from(Trial))
    engine.dispose()
    return count


def test_database_and_media_round_trip_and_refuse_overwriting(site, tmp_path):
    url, media = site
    archive = tmp_path / "b.tar.gz"
    manifest = create_backup(url, archive, media)
    assert manifest.media and manifest.database == "sqlite" and manifest.revision

    target, target_media = f"sqlite:///{tmp_path / 'new.db'}", tmp_path / "new-media"
    restore_backup(archive, target, target_media, replace=False)
    assert trials(target) == trials(url) == 2
    assert (target_media / "videos" / "trial-1.webm").read_bytes().startswith(b"\x1a\x45")

    with pytest.raises(BackupError, match="not empty"):  # a site in use is not overwritten
        restore_backup(archive, target, target_media, replace=False)
    (target_media / "stray").write_text("x")
    restore_backup(archive, target, target_media, replace=True)
    assert not (target_media / "stray").exists() and trials(target) == 2

    with pytest.raises(BackupError, match="names no media folder"):
        restore_backup(archive, f"sqlite:///{tmp_path / 'other.db'}", None, replace=False)
    with pytest.raises(BackupError, match="same kind"):
        restore_backup(archive, "postgresql+psycopg://nobody@127.0.0.1:1/x", None, replace=True)


def _tar(path, members: dict[str, bytes]) -> None:
    with tarfile.open(path, "w:gz") as tar:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))


def test_what_is_not_a_backup_is_refused_and_nothing_escapes(tmp_path):
    target = f"sqlite:///{tmp_path / 'new.db'}"
    (tmp_path / "plain.txt").write_text("hello")
    with pytest.raises(BackupError, match="cannot read"):
        restore_backup(tmp_path / "plain.txt", target, None, replace=False)
    _tar(tmp_path / "none.tar.gz", {"database.sqlite3": b""})
    with pytest.raises(BackupError, match="no manifest"):
        restore_backup(tmp_path / "none.tar.gz", target, None, replace=False)
    manifest = {"format": "forceskill.backup/1", "database": "sqlite", "revision": "0015",
                "media": False, "created_at": "x", "forceskill_version": "0"}  # fmt: skip
    _tar(tmp_path / "escape.tar.gz", {"manifest.json": json.dumps(manifest).encode(),
                                      "../escaped.txt": b"outside"})  # fmt: skip
    with pytest.raises(BackupError):
        restore_backup(tmp_path / "escape.tar.gz", target, None, replace=False)
    assert not (tmp_path / "escaped.txt").exists()
