"""The media store's two backends (issue 25 item 2): the folder and a real S3-compatible server
(moto's, in a subprocess) behave alike: staged parts, complete-only objects, ranges, deletion."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from tests.s3_server import S3Server, s3_server  # noqa: F401 - the fixture

from forceskill.services.media.store import FolderStore, MediaStore, store_for
from forceskill.settings import Settings

SECRET = "test-secret-key-" + "x" * 32


@pytest.fixture(params=["folder", "s3"])
def store(request: pytest.FixtureRequest, tmp_path: Path) -> MediaStore:
    if request.param == "folder":
        return store_for(Settings(secret_key=SECRET, media_dir=tmp_path / "media"))
    server: S3Server = request.getfixturevalue("s3_server")
    settings = Settings(
        secret_key=SECRET,
        media_store="s3",
        media_s3_bucket=server.new_bucket(),
        media_s3_endpoint_url=server.endpoint_url,
    )
    return store_for(settings)


def _local(store: MediaStore, name: str, data: bytes) -> Path:
    path = store.scratch_dir() / name
    path.write_bytes(data)
    return path


def test_staged_parts_assemble_in_order_and_drop(store: MediaStore):
    store.stage("u1", "0000000000000000-a", _local(store, "p1", b"hello "))
    store.stage("u1", "0000000000000006-b", _local(store, "p2", b"world"))
    store.stage("u2", "0000000000000000-c", _local(store, "p3", b"other"))
    assert store.staged_uploads() == {"u1", "u2"}
    into = io.BytesIO()
    store.assemble("u1", ["0000000000000000-a", "0000000000000006-b"], into)
    assert into.getvalue() == b"hello world"
    store.drop_staged("u1", ["0000000000000006-b"])
    store.drop_staged("u2")
    assert store.staged_uploads() == {"u1"}
    store.drop_staged("u1")
    assert store.staged_uploads() == set()


def test_objects_are_put_read_by_range_and_deleted(store: MediaStore):
    data = bytes(range(256)) * 4000  # 1,024,000 bytes: several read pieces
    key = "videos/ab/abcdef.webm"
    assert store.size(key) is None
    store.put(key, _local(store, "video", data), "video/webm")
    assert store.size(key) == len(data)
    assert b"".join(store.read(key, 0, len(data) - 1)) == data
    assert b"".join(store.read(key, 1000, 1999)) == data[1000:2000]
    assert b"".join(store.read(key, len(data) - 1, len(data) - 1)) == data[-1:]
    store.delete(key)
    assert store.size(key) is None
    store.delete(key)  # already gone: no error


def test_a_folder_object_appears_only_complete(tmp_path: Path):
    store = FolderStore(tmp_path / "media")
    source = tmp_path / "elsewhere.bin"
    source.write_bytes(b"x" * 10_000)
    store.put("videos/aa/aa.webm", source, "video/webm")
    assert source.exists()  # copied into a temporary file first, then renamed into place
    assert (tmp_path / "media" / "videos" / "aa" / "aa.webm").stat().st_size == 10_000
    assert list((tmp_path / "media" / "tmp").iterdir()) == []


@pytest.mark.parametrize("key", ["../x", "videos/../../etc", "a//b", "/abs", "vidéo"])
def test_keys_cannot_leave_the_store(store: MediaStore, key: str):
    with pytest.raises(ValueError):
        store.size(key)


def test_the_folder_defaults_beside_the_sqlite_database(tmp_path: Path):
    url = f"sqlite:///{tmp_path}/site.db"
    assert Settings(secret_key=SECRET, database_url=url).media_folder() == tmp_path / "site-media"
    with pytest.raises(ValueError, match="BUCKET"):
        Settings(secret_key=SECRET, media_store="s3")


def test_the_listing_names_every_object_under_a_folder(store: MediaStore):
    store.put("videos/aa/one.webm", _local(store, "one", b"1"), "video/webm")
    store.put("videos/bb/two.webm", _local(store, "two", b"22"), "video/webm")
    store.put("posters/aa/one.jpg", _local(store, "three", b"3"), "image/jpeg")
    listed = dict(store.listing("videos/"))
    assert set(listed) == {"videos/aa/one.webm", "videos/bb/two.webm"}
    assert all(at > 0 for at in listed.values())
    assert list(store.listing("nothing/")) == []
