"""The media store: video bytes outside the database, in a folder (embedded) or an S3 bucket.

Both backends hold the same keys: content-addressed videos and posters
(``videos/ab/<sha256>.webm``), and the staged parts of uploads in progress
(``staging/<upload id>/<part>``), so any server process can take the next PATCH of an upload
begun on another. An object appears only when complete: the folder writes a temporary file and
renames it into place, S3 shows an object only once its (multipart) upload completes.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO, Protocol

from forceskill.settings import Settings

READ_CHUNK = 256 * 1024
"""Bytes per piece when streaming an object out."""


class MediaStore(Protocol):
    """What the media services need of a store; keys are relative, ``/``-separated."""

    name: str

    def scratch_dir(self) -> Path:
        """A local folder for temporary files (on the store's file system where it has one)."""

    def stage(self, upload_id: str, part: str, source: Path) -> None:
        """Keep the local file `source` as staged part `part` of an upload (moved or copied)."""

    def assemble(self, upload_id: str, parts: list[str], into: BinaryIO) -> None:
        """Write the staged `parts` of an upload, in order, into `into`."""

    def drop_staged(self, upload_id: str, parts: list[str] | None = None) -> None:
        """Remove the named staged parts of an upload (all of them when `parts` is None)."""

    def staged_uploads(self) -> set[str]:
        """The upload ids that have staged parts."""

    def put(self, key: str, source: Path, content_type: str) -> None:
        """Store the local file `source` under `key`, visible only once complete."""

    def size(self, key: str) -> int | None:
        """The object's length in bytes, or None when there is no such object."""

    def read(self, key: str, start: int, end: int) -> Iterator[bytes]:
        """The object's bytes `start` to `end` inclusive, in pieces."""

    def delete(self, key: str) -> None:
        """Remove the object (no error when it is already gone)."""

    def listing(self, folder: str) -> Iterator[tuple[str, float]]:
        """Every object under `folder` (a key prefix ending in ``/``): key, epoch s modified."""


def _safe_name(name: str) -> str:
    """A single path segment of our own making; anything else is a bug."""
    if not name or "/" in name or name in (".", "..") or not name.isascii():
        raise ValueError(f"not a store name segment: {name!r}")
    return name


class FolderStore:
    """Objects as files under one directory; complete files renamed into place."""

    name = "folder"

    def __init__(self, root: Path) -> None:
        self.root = root

    def _path(self, key: str) -> Path:
        parts = key.split("/")
        for part in parts:
            _safe_name(part)
        return self.root.joinpath(*parts)

    def scratch_dir(self) -> Path:
        path = self.root / "tmp"
        path.mkdir(parents=True, exist_ok=True)
        return path

    def _into_place(self, source: Path, target: Path) -> None:
        """Rename `source` to `target` (a copy to a temporary file first when not ours)."""
        target.parent.mkdir(parents=True, exist_ok=True)
        scratch = self.scratch_dir()
        if source.parent != scratch:
            temporary = scratch / uuid.uuid4().hex
            shutil.copyfile(source, temporary)
            source = temporary
        os.replace(source, target)

    def stage(self, upload_id: str, part: str, source: Path) -> None:
        target = self.root / "staging" / _safe_name(upload_id) / _safe_name(part)
        self._into_place(source, target)

    def assemble(self, upload_id: str, parts: list[str], into: BinaryIO) -> None:
        folder = self.root / "staging" / _safe_name(upload_id)
        for part in parts:
            with (folder / _safe_name(part)).open("rb") as piece:
                shutil.copyfileobj(piece, into, READ_CHUNK)

    def drop_staged(self, upload_id: str, parts: list[str] | None = None) -> None:
        folder = self.root / "staging" / _safe_name(upload_id)
        if parts is None:
            shutil.rmtree(folder, ignore_errors=True)
            return
        for part in parts:
            (folder / _safe_name(part)).unlink(missing_ok=True)

    def staged_uploads(self) -> set[str]:
        folder = self.root / "staging"
        return {p.name for p in folder.iterdir()} if folder.is_dir() else set()

    def put(self, key: str, source: Path, content_type: str) -> None:
        self._into_place(source, self._path(key))

    def size(self, key: str) -> int | None:
        try:
            return self._path(key).stat().st_size
        except FileNotFoundError:
            return None

    def read(self, key: str, start: int, end: int) -> Iterator[bytes]:
        with self._path(key).open("rb") as file:
            file.seek(start)
            left = end - start + 1
            while left > 0 and (piece := file.read(min(READ_CHUNK, left))):
                left -= len(piece)
                yield piece

    def delete(self, key: str) -> None:
        self._path(key).unlink(missing_ok=True)

    def listing(self, folder: str) -> Iterator[tuple[str, float]]:
        base = self._path(folder.rstrip("/"))
        if base.is_dir():
            for path in base.rglob("*"):
                if path.is_file():
                    yield path.relative_to(self.root).as_posix(), path.stat().st_mtime


class S3Store:
    """Objects in an S3-compatible bucket under this site's prefix (boto3)."""

    name = "s3"

    def __init__(self, client: Any, bucket: str, prefix: str) -> None:
        self.client = client
        self.bucket = bucket
        self.prefix = prefix

    def _key(self, key: str) -> str:
        for part in key.split("/"):
            _safe_name(part)
        return self.prefix + key

    def _staged(self, upload_id: str, part: str | None = None) -> str:
        base = f"{self.prefix}staging/{_safe_name(upload_id)}/"
        return base if part is None else base + _safe_name(part)

    def scratch_dir(self) -> Path:
        path = Path(tempfile.gettempdir()) / "forceskill-media"
        path.mkdir(exist_ok=True)
        return path

    def stage(self, upload_id: str, part: str, source: Path) -> None:
        self.client.upload_file(str(source), self.bucket, self._staged(upload_id, part))
        source.unlink(missing_ok=True)

    def assemble(self, upload_id: str, parts: list[str], into: BinaryIO) -> None:
        for part in parts:
            body = self.client.get_object(Bucket=self.bucket, Key=self._staged(upload_id, part))
            shutil.copyfileobj(body["Body"], into, READ_CHUNK)

    def _list(self, prefix: str) -> Iterator[str]:
        pages = self.client.get_paginator("list_objects_v2").paginate(
            Bucket=self.bucket, Prefix=prefix
        )
        for page in pages:
            for item in page.get("Contents", []):
                yield item["Key"]

    def drop_staged(self, upload_id: str, parts: list[str] | None = None) -> None:
        if parts is None:
            keys = list(self._list(self._staged(upload_id)))
        else:
            keys = [self._staged(upload_id, part) for part in parts]
        for start in range(0, len(keys), 1000):  # DeleteObjects takes at most 1,000 keys
            batch = [{"Key": key} for key in keys[start : start + 1000]]
            self.client.delete_objects(Bucket=self.bucket, Delete={"Objects": batch})

    def staged_uploads(self) -> set[str]:
        base = f"{self.prefix}staging/"
        return {key[len(base) :].split("/", 1)[0] for key in self._list(base)}

    def put(self, key: str, source: Path, content_type: str) -> None:
        extra = {"ContentType": content_type}
        self.client.upload_file(str(source), self.bucket, self._key(key), ExtraArgs=extra)

    def size(self, key: str) -> int | None:
        from botocore.exceptions import ClientError

        try:
            head = self.client.head_object(Bucket=self.bucket, Key=self._key(key))
        except ClientError as exc:
            if exc.response.get("Error", {}).get("Code") in ("404", "NoSuchKey", "NotFound"):
                return None
            raise
        return int(head["ContentLength"])

    def read(self, key: str, start: int, end: int) -> Iterator[bytes]:
        response = self.client.get_object(
            Bucket=self.bucket, Key=self._key(key), Range=f"bytes={start}-{end}"
        )
        body = response["Body"]
        try:
            while piece := body.read(READ_CHUNK):
                yield piece
        finally:
            body.close()

    def delete(self, key: str) -> None:
        self.client.delete_object(Bucket=self.bucket, Key=self._key(key))

    def listing(self, folder: str) -> Iterator[tuple[str, float]]:
        pages = self.client.get_paginator("list_objects_v2").paginate(
            Bucket=self.bucket, Prefix=self._key(folder.rstrip("/")) + "/"
        )
        for page in pages:
            for item in page.get("Contents", []):
                yield item["Key"][len(self.prefix) :], item["LastModified"].timestamp()


def store_for(settings: Settings) -> MediaStore:
    """The store the settings name (the folder beside the database by default)."""
    if settings.media_store == "folder":
        return FolderStore(settings.media_folder().resolve())
    import boto3

    client = boto3.client(
        "s3", endpoint_url=settings.media_s3_endpoint_url, region_name=settings.media_s3_region
    )
    return S3Store(client, settings.media_s3_bucket, settings.media_s3_prefix)
