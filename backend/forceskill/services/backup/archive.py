"""The backup archive: ``manifest.json``, the database copy and the media folder, in one
gzipped tar written next to OUT and renamed into place (a partial archive never exists).

The media folder is the site's folder store of videos (docs/video.md), when it keeps them in
one: :func:`media_folder` reads it from the settings, and backup and restore take it as given.
"""

from __future__ import annotations

import json
import os
import shutil
import tarfile
import tempfile
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from forceskill import __version__
from forceskill.services.backup.database import (
    BackupError,
    dump_postgres,
    has_tables,
    kind_of,
    restore_postgres,
    restore_sqlite,
    snapshot_sqlite,
)
from forceskill.settings import Settings
from forceskill.storage.migrate import current, upgrade

FORMAT = "forceskill.backup/1"
DATABASE_MEMBER = {"sqlite": "database.sqlite3", "postgresql": "database.pgdump"}
MEDIA_MEMBER = "media"


@dataclass(frozen=True)
class Manifest:
    """What an archive holds: the database's kind and schema revision, whether media."""

    database: str
    revision: str | None
    media: bool
    created_at: str
    forceskill_version: str

    def to_json(self) -> bytes:
        return json.dumps({"format": FORMAT, **self.__dict__}, indent=2).encode()

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Manifest:
        if data.get("format") != FORMAT:
            raise BackupError(f"not a forceskill backup: 'format' must be {FORMAT!r}")
        return cls(**{k: data[k] for k in cls.__dataclass_fields__})


def media_folder(settings: Settings) -> Path | None:
    """The site's media folder (the folder store's, ``Settings.media_folder``), or None when
    its videos are in an S3 bucket, which the bucket's own versioning or replication keeps."""
    return settings.media_folder() if settings.media_store == "folder" else None


def create_backup(url: str, out: Path, media: Path | None) -> Manifest:
    """Archive the database at ``url`` (consistent while the server writes) and ``media``
    (if it exists) into ``out``."""
    kind = kind_of(url)
    out = out.resolve()
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=".backup-") as work:
        copy = Path(work) / DATABASE_MEMBER[kind]
        if kind == "sqlite":
            snapshot_sqlite(url, copy)
        else:
            dump_postgres(url, copy)
        with_media = media is not None and media.is_dir()
        manifest = Manifest(
            database=kind,
            revision=current(url),
            media=with_media,
            created_at=datetime.now(UTC).isoformat(),
            forceskill_version=__version__,
        )
        (Path(work) / "manifest.json").write_bytes(manifest.to_json())
        partial = Path(work) / "archive.tar.gz"
        with tarfile.open(partial, "w:gz") as tar:
            tar.add(Path(work) / "manifest.json", arcname="manifest.json")
            tar.add(copy, arcname=copy.name)
            if with_media:
                tar.add(media, arcname=MEDIA_MEMBER)  # type: ignore[arg-type]
        os.replace(partial, out)
    return manifest


def read_manifest(tar: tarfile.TarFile) -> Manifest:
    """The archive's manifest; BackupError for anything that is not a forceskill backup."""
    try:
        member = tar.extractfile("manifest.json")
    except KeyError:
        member = None
    if member is None:
        raise BackupError("not a forceskill backup: no manifest.json")
    try:
        return Manifest.from_json(json.load(member))
    except (ValueError, KeyError, TypeError) as exc:
        raise BackupError(f"not a forceskill backup: unreadable manifest ({exc})") from None


def restore_backup(archive: Path, url: str, media: Path | None, *, replace: bool) -> Manifest:
    """Restore ``archive`` into the database at ``url`` (then migrated to this version's
    schema) and its media into ``media``. A target holding tables or files is refused unless
    ``replace``: a restore overwrites what it holds."""
    kind = kind_of(url)
    try:
        with tempfile.TemporaryDirectory(prefix="forceskill-restore-") as work:
            manifest = _restore_into(archive, Path(work), url, kind, media, replace)
    except (OSError, tarfile.TarError) as exc:
        raise BackupError(f"cannot read {archive}: {exc}") from None
    upgrade(url)
    return manifest


def _restore_into(
    archive: Path, work: Path, url: str, kind: str, media: Path | None, replace: bool
) -> Manifest:
    with tarfile.open(archive, "r:gz") as tar:
        manifest = read_manifest(tar)
        if manifest.database != kind:
            raise BackupError(
                f"the backup holds a {manifest.database} database and the target is {kind}: "
                "restore into the same kind of database"
            )
        if manifest.media and media is None:
            raise BackupError("the backup holds media but this site names no media folder")
        if not replace:
            _refuse_if_occupied(url, media if manifest.media else None)
        tar.extractall(work, filter="data")  # regular files under ``work`` only
    copy = work / DATABASE_MEMBER[kind]
    if not copy.is_file():
        raise BackupError(f"the backup lacks its database ({DATABASE_MEMBER[kind]})")
    if kind == "sqlite":
        restore_sqlite(copy, url)
    else:
        restore_postgres(copy, url)
    if manifest.media and media is not None:
        _restore_media(work / MEDIA_MEMBER, media)
    return manifest


def _refuse_if_occupied(url: str, media: Path | None) -> None:
    if has_tables(url):
        raise BackupError("the target database is not empty: pass --replace to overwrite it")
    if media is not None and media.exists() and any(media.iterdir()):
        raise BackupError(f"the media folder {media} is not empty: pass --replace to overwrite")


def _restore_media(source: Path, media: Path) -> None:
    """Copy the archived media folder beside ``media``, then swap it in (the old one removed)."""
    media.parent.mkdir(parents=True, exist_ok=True)
    staged = media.with_name(media.name + ".restoring")
    shutil.rmtree(staged, ignore_errors=True)
    shutil.copytree(source, staged)
    if media.exists():
        old = media.with_name(media.name + ".replaced")
        os.replace(media, old)
        shutil.rmtree(old)
    os.replace(staged, media)
