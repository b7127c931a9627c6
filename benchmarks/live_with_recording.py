"""The live force path's latency with and without a concurrent video recording (issue 25).

Run: ``python3 benchmarks/live_with_recording.py [--seconds 20] [--rounds 2]``.

The server and its 30 Hz serial-ingest latency measurement are those of ``benchmarks/ingest.py``
(emulator write -> live WebSocket client receive). Each round measures ``--seconds`` alone and
``--seconds`` while a recording is uploaded as the Live page uploads it: a tus upload with a
deferred length, one PATCH a second of a VP8 clip of the same length (640x480, random texture,
about 0.5 MB/s), the last PATCH declaring the length, so the server also assembles, remuxes,
probes and stores the video inside the window. Printed: p50 and p99 of each condition over all
rounds, and their ratio (goal: the recording does not slow the force path, ratio near 1).
"""

from __future__ import annotations

import argparse
import base64
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the clip maker lives with the tests
sys.path.insert(0, str(ROOT / "benchmarks"))

from ingest import SECRET, Site, serial_latency  # noqa: E402
from tests.media_clips import make_webm  # noqa: E402

from forceskill.services.accounts.access import ROLE_SCOPES, Principal  # noqa: E402
from forceskill.services.accounts.users import create_token  # noqa: E402
from forceskill.storage.models import Subject, UserRole  # noqa: E402
from forceskill.storage.models_media import SubjectConsent  # noqa: E402

TUS = {"Tus-Resumable": "1.0.0"}


def writer_token(site: Site) -> str:
    """The trainee's consent to video and a token that may upload it."""
    with site.db() as session:
        subject = session.get_one(Subject, site.subject_id)
        session.add(SubjectConsent(subject_id=subject.id, video=True, research=False))
        principal = Principal(subject.user, ROLE_SCOPES[UserRole.TRAINEE], "session")
        token = create_token(session, SECRET, principal, name="video", scopes=["write"]).token
        session.commit()
    return token


def record(site: Site, token: str, clip: bytes, seconds: float, done: list[float]) -> None:
    """Upload `clip` as a recording of `seconds` does: a PATCH a second, then the length."""
    trial_id = site.new_trial()
    headers = {**TUS, "Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=site.url, headers=headers, timeout=120) as client:
        meta = f"trial_id {base64.b64encode(str(trial_id).encode()).decode()}," + (
            f"filetype {base64.b64encode(b'video/webm').decode()}"
        )
        created = client.post("/api/v1/uploads", headers={"Upload-Defer-Length": "1",
                                                          "Upload-Metadata": meta})  # fmt: skip
        location = created.headers["Location"]
        pieces = max(1, int(seconds) - 1)
        size = -(-len(clip) // pieces)
        for k in range(pieces):
            start = time.monotonic()
            last = k == pieces - 1
            extra = {"Upload-Length": str(len(clip))} if last else {}
            response = client.patch(
                location,
                content=clip[k * size : (k + 1) * size],
                headers={"Upload-Offset": str(k * size),
                         "Content-Type": "application/offset+octet-stream", **extra},
            )  # fmt: skip
            assert response.status_code == 204, response.text
            if not last:
                time.sleep(max(0.0, 1.0 - (time.monotonic() - start)))
    done.append(time.monotonic())


def describe(name: str, latencies: np.ndarray) -> float:
    p50, p99 = np.percentile(latencies * 1e3, [50, 99])
    print(f"  {name:34s} n={latencies.size:6d}  p50 {p50:6.1f} ms  p99 {p99:6.1f} ms")
    return float(p99)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        clip = make_webm(Path(folder) / "clip.webm", seconds=args.seconds, size=(640, 480),
                         noisy=True).read_bytes()  # fmt: skip
        site = Site(Path(folder))
        try:
            token = writer_token(site)
            alone, recording = [], []
            for _ in range(args.rounds):
                alone.append(serial_latency(site, 30, args.seconds))
                done: list[float] = []
                uploader = threading.Thread(
                    target=record, args=(site, token, clip, args.seconds, done)
                )
                uploader.start()
                recording.append(serial_latency(site, 30, args.seconds))
                uploader.join()
                assert done, "the recording's upload failed"
        finally:
            site.close()
    print(f"live force path, 30 Hz serial ingest, {args.rounds} x {args.seconds:g} s each;"
          f" recording {len(clip) / 1e6:.1f} MB over {args.seconds:g} s")  # fmt: skip
    base = describe("alone", np.concatenate(alone))
    loaded = describe("with a recording uploading", np.concatenate(recording))
    print(f"  p99 ratio (recording / alone): {loaded / base:.2f}")


if __name__ == "__main__":
    main()
