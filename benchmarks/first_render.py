"""How fast do the trial report and the cohort page show something, and settle, in chromium?

Starts `forceskill demo` on a fresh SQLite file (or uses --url with --password of its
instructor), logs the instructor in and opens a fitted reference trial's report and the
cohort page, each --runs times with an empty cache (a new browser context: the first visit)
and once more in that context (a repeat visit, the cache as the server's headers allow). Per
load it notes, from the page's own clock (ms since navigation start):

- text: the report's body is shown (the header, the reading, the tables);
- figure: the first figure is drawn;
- settled: every shown figure is drawn and the status line is gone, or the last response
  ended if later (the trial's ratings come after its figures);
- bytes: what came over the wire (resource timing's transferSize, navigation included).

The same-run baseline is the login page (no figures, no plotly.js) loaded with an empty cache:
its `load` event. Printed: medians per page and visit, each time also as a ratio to the
baseline, on the loopback and on an emulated link (--mbit, --rtt-ms: Chrome's network
throttling, which counts bytes as they travel, so compression shows).

    python3 benchmarks/first_render.py [--runs 5] [--mbit 20] [--rtt-ms 40]
    python3 benchmarks/first_render.py --url http://127.0.0.1:8000 --password PASSWORD
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
from collections import deque
from pathlib import Path

from playwright.sync_api import sync_playwright

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
INSTRUCTOR = "instructor@forceskill.local"
# Runs before the page's scripts (Playwright injects it past the CSP) and notes, every 5 ms,
# when each milestone first holds.
MILESTONES = """
window.__marks = {};
const held = {
  text: () => { const b = document.getElementById('report-body'); return b && !b.hidden; },
  figure: () => document.querySelector('.figure[data-rendered]') !== null,
  settled: () => {
    const s = document.getElementById('report-status');
    if (!s || !s.hidden) return false;
    return [...document.querySelectorAll('.figure.loading')].every((f) => f.offsetParent === null);
  },
};
const timer = setInterval(() => {
  for (const [name, test] of Object.entries(held)) {
    if (!(name in window.__marks) && test()) window.__marks[name] = performance.now();
  }
  if (Object.keys(window.__marks).length === 3) clearInterval(timer);
}, 5);
"""
READ = """() => {
  const entries = [...performance.getEntriesByType('navigation'),
                   ...performance.getEntriesByType('resource')];
  return { marks: window.__marks,
           last: Math.max(...entries.map((e) => e.responseEnd)),
           bytes: entries.reduce((n, e) => n + e.transferSize, 0) };
}"""


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_demo(folder: Path, port: int) -> tuple[subprocess.Popen[str], str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("FORCESKILL_")}
    process = subprocess.Popen(
        [sys.executable, "-m", "forceskill.cli", "demo", "--port", str(port)],
        cwd=folder,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    password = ""
    assert process.stdout is not None
    for line in process.stdout:
        if match := re.match(rf"\s+{re.escape(INSTRUCTOR)}\s+(\S+)$", line):
            password = match.group(1)
        if "Uvicorn running" in line:
            threading.Thread(target=lambda: deque(process.stdout, maxlen=0), daemon=True).start()
            return process, password
    raise SystemExit("forceskill demo did not start")


def measure(context, url: str, link: dict | None) -> dict[str, float]:  # type: ignore[type-arg]
    """One load of `url` in `context`: its milestones (ms) and bytes over the wire."""
    page = context.new_page()
    if link is not None:
        cdp = context.new_cdp_session(page)
        cdp.send("Network.enable")
        cdp.send("Network.emulateNetworkConditions", link)
    page.goto(url)
    if "/login" in url:
        page.wait_for_load_state("load")
        result = {
            "load": page.evaluate(
                "() => performance.getEntriesByType('navigation')[0].loadEventEnd"
            )
        }
    else:
        page.wait_for_function(
            "() => Object.keys(window.__marks || {}).length === 3", timeout=120_000
        )
        page.wait_for_load_state("networkidle")
        read = page.evaluate(READ)
        marks = read["marks"]
        result = {
            "text": marks["text"],
            "figure": marks["figure"],
            "settled": max(marks["settled"], read["last"]),
            "bytes": read["bytes"],
        }
    page.close()
    return result


def median(loads: list[dict[str, float]]) -> dict[str, float]:
    return {key: statistics.median(load[key] for load in loads) for key in loads[0]}


def run(
    browser, base: str, password: str, pages: dict[str, str], runs: int, link: dict | None
) -> None:  # type: ignore[type-arg]
    """Print the medians of `runs` first and repeat visits of each page against the baseline."""

    def context():  # type: ignore[no-untyped-def]
        made = browser.new_context(viewport={"width": 1280, "height": 800})
        made.add_init_script(MILESTONES)
        login = made.request.post(
            base + "/api/v1/auth/login", data={"email": INSTRUCTOR, "password": password}
        )
        assert login.ok, login.text()
        return made

    baseline_loads = []
    for _ in range(runs):
        made = context()
        baseline_loads.append(measure(made, base + "/login", link))
        made.close()
    baseline = median(baseline_loads)["load"]
    print(f"  baseline: login page, empty cache, load event {baseline:.0f} ms")
    print(
        f"  {'page':<8} {'visit':<7} {'text ms':>8} {'figure ms':>10} {'settled ms':>11} "
        f"{'text/base':>10} {'settled/base':>13} {'bytes':>10}"
    )
    for name, path in pages.items():
        first, repeat = [], []
        for _ in range(runs):
            made = context()
            first.append(measure(made, base + path, link))
            repeat.append(measure(made, base + path, link))
            made.close()
        for visit, loads in (("first", first), ("repeat", repeat)):
            m = median(loads)
            print(
                f"  {name:<8} {visit:<7} {m['text']:>8.0f} {m['figure']:>10.0f} "
                f"{m['settled']:>11.0f} {m['text'] / baseline:>10.2f} "
                f"{m['settled'] / baseline:>13.2f} {m['bytes']:>10.0f}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--mbit", type=float, default=20.0, help="emulated link, Mbit/s down")
    parser.add_argument("--rtt-ms", type=float, default=40.0, help="emulated round trip, ms")
    parser.add_argument("--url", help="a running demo site (else one is started)")
    parser.add_argument("--password", help="its instructor's password (with --url)")
    args = parser.parse_args()

    server = None
    if args.url:
        base, password = args.url.rstrip("/"), args.password or ""
    else:
        port = free_port()
        folder = Path(tempfile.mkdtemp(prefix="forceskill-render-bench-"))
        server, password = start_demo(folder, port)
        base = f"http://127.0.0.1:{port}"
    link = {
        "offline": False,
        "latency": args.rtt_ms,
        "downloadThroughput": args.mbit * 1e6 / 8,
        "uploadThroughput": args.mbit * 1e6 / 8,
    }
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            probe = browser.new_context()
            probe.request.post(
                base + "/api/v1/auth/login", data={"email": INSTRUCTOR, "password": password}
            )
            items = probe.request.get(base + "/api/v1/trials?page_size=100").json()["items"]
            probe.close()
            fitted = next(t for t in items if t["status"] == "fitted")
            pages = {"trial": f"/trial?id={fitted['id']}", "cohort": "/cohort"}
            for title, conditions in (
                ("loopback", None),
                (f"{args.mbit:g} Mbit/s, {args.rtt_ms:g} ms RTT", link),
            ):
                print(f"{title} (median of {args.runs}; trial {fitted['label']}):")
                run(browser, base, password, pages, args.runs, conditions)
            browser.close()
    finally:
        if server is not None:
            server.terminate()
            server.wait(timeout=30)


if __name__ == "__main__":
    main()
