"""tus upload throughput against a plain file copy of the same bytes (issue 25), in one run.

Run: ``python3 benchmarks/media_upload.py [--seconds 20] [--chunk-mib 1] [--rounds 3]``.

A fresh SQLite file gets the test world (tests/factories.py) and a trainee's consent to video;
``forceskill serve`` runs on it with the folder store. A VP8 WebM clip of ``--seconds`` at
640x480 (random texture, 4 Mbit/s) is made with PyAV. Each round then times, on the same machine:

1. a plain copy of the clip to a new file in the store's folder (``shutil.copyfile`` + fsync);
2. a tus upload of it over HTTP on the loopback (httpx, one keep-alive connection): creation,
   PATCHes of ``--chunk-mib`` MiB, the last one answered once the server has assembled,
   remuxed, probed, hashed and stored the video and made its poster.

Printed: MB/s of each (median of the rounds), their ratio, and the share of the upload's time
spent in its last PATCH (completion). Times depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the clip maker, the world and the tus helpers live with the tests

import httpx  # noqa: E402
from tests import factories  # noqa: E402
from tests import tus_client as tus  # noqa: E402
from tests.media_clips import make_webm  # noqa: E402
from tests.scaleout.servers import ServerProcess  # noqa: E402

from forceskill.storage.engine import make_engine, make_session_factory  # noqa: E402
from forceskill.storage.migrate import upgrade  # noqa: E402
from forceskill.storage.models_media import SubjectConsent  # noqa: E402


def seed(database_url: str) -> tuple[str, int]:
    """The world, the trainee's consent to video; the trainee's email and a trial id."""
    engine = make_engine(database_url)
    try:
        with make_session_factory(engine)() as session:
            world = factories.build_world(session)
            session.add(SubjectConsent(subject_id=world.subject.id, video=True, research=False))
            session.commit()
            return world.trainee.email, world.trial.id
    finally:
        engine.dispose()


def copy_once(clip: Path, folder: Path) -> float:
    target = folder / f"copy-{time.monotonic_ns()}.webm"
    start = time.perf_counter()
    shutil.copyfile(clip, target)
    with target.open("rb") as copied:
        os.fsync(copied.fileno())
    elapsed = time.perf_counter() - start
    target.unlink()
    return elapsed


def upload_once(
    client: httpx.Client, data: bytes, trial_id: int, chunk: int
) -> tuple[float, float]:
    """(seconds for the whole upload, seconds of its last PATCH)."""
    start = time.perf_counter()
    created = tus.create(client, len(data), trial_id=trial_id, filetype="video/webm")
    assert created.status_code == 201, created.text
    location, last = created.headers["Location"], 0.0
    for offset in range(0, len(data), chunk):
        before = time.perf_counter()
        response = tus.patch(client, location, offset, data[offset : offset + chunk])
        assert response.status_code == 204, response.text
        last = time.perf_counter() - before
    return time.perf_counter() - start, last


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--chunk-mib", type=float, default=1.0)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder_name:
        folder = Path(folder_name)
        database_url = f"sqlite:///{folder / 'bench.db'}"
        upgrade(database_url)
        email, trial_id = seed(database_url)
        clip = make_webm(folder / "clip.webm", seconds=args.seconds, size=(640, 480), noisy=True)
        data = clip.read_bytes()
        media = folder / "bench-media"
        media.mkdir()
        server = ServerProcess(folder / "server.log", {"FORCESKILL_DATABASE_URL": database_url})
        server.spawn()
        try:
            server.wait_ready()
            with httpx.Client(base_url=server.url, timeout=300) as client:
                login = {"email": email, "password": factories.PASSWORD}
                response = client.post("/api/v1/auth/login", json=login)
                client.headers["X-CSRF-Token"] = response.json()["csrf_token"]
                chunk = int(args.chunk_mib * 1024 * 1024)
                copies, uploads, lasts = [], [], []
                for _ in range(args.rounds):
                    copies.append(copy_once(clip, media))
                    whole, last = upload_once(client, data, trial_id, chunk)
                    uploads.append(whole)
                    lasts.append(last / whole)
        finally:
            server.stop()
    megabytes = len(data) / 1e6
    copy_s, upload_s = statistics.median(copies), statistics.median(uploads)
    print(f"clip: {megabytes:.2f} MB ({args.seconds:g} s of 640x480 VP8), {args.rounds} rounds")
    print(f"plain copy:  {megabytes / copy_s:8.1f} MB/s  (median {copy_s * 1000:.1f} ms)")
    print(f"tus upload:  {megabytes / upload_s:8.1f} MB/s  (median {upload_s * 1000:.1f} ms, "
          f"{args.chunk_mib:g} MiB PATCHes)")  # fmt: skip
    completion = statistics.median(lasts) * 100
    print(f"upload / copy time: {upload_s / copy_s:.1f}x; "
          f"last PATCH (completion): {completion:.0f} % of the upload")  # fmt: skip
    print(f"load average (1 min): {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
