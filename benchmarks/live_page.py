"""Does the live page keep up with a 1 kHz scalpel without its memory growing without bound?

Starts `forceskill demo` on a fresh SQLite file, records a trial at 1 kHz from the emulated
scalpel (server-side serial ingest), opens /live?trial=ID in Debian chromium and, for
--minutes, samples the page's JavaScript heap (Chrome DevTools metrics), the points held by the
trace and the live messages received. Prints the series and the heap (after a full
collection) at the end against the heap after the warm-up (the baseline of this run): bounded
memory means a ratio near 1 while messages keep arriving. The emulator replays the demo trial's
12 incisions, then rests (zeros at the same rate) until the end, so the page keeps receiving.

    python3 benchmarks/live_page.py [--minutes 5] [--rate 1000]
    python3 benchmarks/live_page.py --minutes 30    # the half-hour session of a trainee
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from pathlib import Path

from playwright.sync_api import sync_playwright

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--js-flags=--expose-gc",  # readings are taken after a full collection, so they compare
]  # fmt: skip
TRAINEE = "trainee@forceskill.local"


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_demo(folder: Path, port: int) -> tuple[subprocess.Popen[str], str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("FORCESKILL_")}
    process = subprocess.Popen(
        [sys.executable, "-m", "forceskill.cli", "demo", "--port", str(port)],
        cwd=folder, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    password = ""
    assert process.stdout is not None
    for line in process.stdout:
        if match := re.match(rf"\s+{re.escape(TRAINEE)}\s+(\S+)$", line):
            password = match.group(1)
        if "Uvicorn running" in line:
            # keep reading what it logs: a full pipe would block the server after ~10 minutes
            threading.Thread(target=lambda: deque(process.stdout, maxlen=0), daemon=True).start()
            return process, password
    raise SystemExit("forceskill demo did not start")


def heap_mb(page, cdp) -> float:  # type: ignore[no-untyped-def]
    """Live JavaScript heap after a full garbage collection, in MB."""
    page.evaluate("() => window.gc()")
    metrics = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}
    return metrics["JSHeapUsedSize"] / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=5.0)
    parser.add_argument("--rate", type=float, default=1000.0, help="scalpel sample rate, Hz")
    parser.add_argument("--every", type=float, default=15.0, help="seconds between readings")
    parser.add_argument("--warmup", type=float, default=30.0, help="seconds before the baseline")
    args = parser.parse_args()

    folder = Path(tempfile.mkdtemp(prefix="forceskill-live-bench-"))
    port = free_port()
    server, password = start_demo(folder, port)
    base = f"http://127.0.0.1:{port}"
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(base + "/login")
            page.get_by_label("Email").fill(TRAINEE)
            page.get_by_label("Password").fill(password)
            page.get_by_role("button", name="Log in").click()
            page.wait_for_url("**/trials")
            me = page.request.get(base + "/api/v1/auth/status").json()["user"]
            headers = {"X-CSRF-Token": me["csrf_token"]}
            trial = page.request.post(
                base + "/api/v1/trials",
                data={"subject_id": me["subject_id"], "sample_rate_hz": args.rate},
                headers=headers,
            ).json()
            session = page.request.post(
                base + "/api/v1/ingest/sessions",
                data={"trial_id": trial["id"], "port": "emulator", "incisions_per_trial": 100},
                headers=headers,
            )
            assert session.ok, session.text()
            page.goto(f"{base}/live?trial={trial['id']}")
            page.wait_for_function(
                "() => window.forceskillLive && window.forceskillLive.messages > 0"
            )
            cdp = page.context.new_cdp_session(page)
            cdp.send("Performance.enable")
            at_start = heap_mb(page, cdp)
            time.sleep(args.warmup)
            baseline = heap_mb(page, cdp)
            started = time.monotonic()
            first_messages = page.evaluate("() => window.forceskillLive.messages")
            print(f"live page at {args.rate:g} Hz for {args.minutes:g} min; heap at start "
                  f"{at_start:.2f} MB, baseline after {args.warmup:g} s warm-up: "
                  f"{baseline:.2f} MB")  # fmt: skip
            columns = ("t (s)", "heap (MB)", "ratio", "points", "msg/s", "rate Hz", "state")
            print(" ".join(f"{c:>9}" for c in columns))
            last_messages, last_time = first_messages, started
            heaps = []
            while (elapsed := time.monotonic() - started) < args.minutes * 60:
                time.sleep(args.every)
                now = time.monotonic()
                stats = page.evaluate(
                    "() => [window.forceskillLive.messages, window.forceskillLive.t.length,"
                    " document.getElementById('rate').textContent,"
                    " document.querySelector('#connection .text').textContent]"
                )
                heap = heap_mb(page, cdp)
                heaps.append(heap)
                rate = (stats[0] - last_messages) / (now - last_time)
                last_messages, last_time = stats[0], now
                row = (f"{now - started:.0f}", f"{heap:.2f}", f"{heap / baseline:.2f}",
                       str(stats[1]), f"{rate:.1f}", stats[2], stats[3])  # fmt: skip
                print(" ".join(f"{c:>9}" for c in row), flush=True)
            second_half = heaps[len(heaps) // 2 :]
            print(f"heap: baseline {baseline:.2f} MB, max {max(heaps):.2f} MB, "
                  f"end {heaps[-1]:.2f} MB, end/baseline {heaps[-1] / baseline:.2f}, "
                  f"max of second half / baseline {max(second_half) / baseline:.2f}")  # fmt: skip
            print(f"messages: {last_messages - first_messages} in {elapsed:.0f} s; heap at start "
                  f"{at_start:.2f} MB, at end {heaps[-1]:.2f} MB; incision cards "
                  f"{page.locator('.incision').count()}; socket reconnects "
                  f"{page.evaluate('() => window.forceskillLive.socket.reconnects')}")  # fmt: skip
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=30)


if __name__ == "__main__":
    main()
