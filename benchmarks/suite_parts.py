"""The costliest setup steps of ``./scripts/test``, each timed the old way and the new way in one
run (issue 11: the suite under 20 minutes on 2 cores). Ratios are old / new, same machine, same
load.

Run: ``python3 benchmarks/suite_parts.py [--parts app,venv,toolchain,xdist] [--repeat 1]``.

- ``toolchain``: ``scripts/test``'s install of the checkout with the test extras at the lock's
  versions into a fresh venv, by pip (cache warm) against the locked uv with an empty cache.
- ``xdist``: a selection of the suite (``SUITE_PARTS_TESTS``, default the browser and CLI tests)
  in one pytest process against two pytest-xdist workers grouped by file, as scripts/test runs
  (``SUITE_PARTS_WORKERS``, default ``1,2``, says which numbers of processes to compare).
- ``app``: what most tests pay first, an app made by the factory, its lifespan entered and two
  requests answered (``tests/conftest.py``'s ``app`` and ``client``), with routes built for that
  app alone (the old way: the routers included afresh into each app) against the process's
  routes shared (``create_app``); ``SUITE_PARTS_APPS`` apps each (default 10).
- ``venv``: the packaging tests' fresh venv (base interpreter) holding the wheel and the lock's
  dependencies, installed by pip (its cache warm, as in earlier suite runs) against the locked
  uv with an empty cache (a new machine) and with its cache filled (every later run).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.packaging.install import (  # noqa: E402
    LOCK,
    base_python,
    build_wheel,
    clean_env,
    install_in_fresh_venv,
    run,
)


def timed(step: Callable[[], object]) -> float:
    """Seconds ``step`` took on the monotonic clock."""
    start = time.monotonic()
    step()
    return time.monotonic() - start


def venv_part(work: Path) -> dict[str, float]:
    """The fresh-venv install three ways; each gets its own empty folder."""
    wheel = build_wheel(work / "wheel")
    uv_cache = work / "uv-cache"
    return {
        "pip (warm pip cache)": timed(lambda: install_in_fresh_venv(wheel, work / "v-pip", "pip")),
        "uv, empty cache": timed(
            lambda: install_in_fresh_venv(wheel, work / "v-uv1", "uv", UV_CACHE_DIR=str(uv_cache))
        ),
        "uv, filled cache": timed(
            lambda: install_in_fresh_venv(wheel, work / "v-uv2", "uv", UV_CACHE_DIR=str(uv_cache))
        ),
    }


def toolchain_part(work: Path) -> dict[str, float]:
    """``scripts/test``'s own install (the checkout editable with the test extras at the lock's
    versions) into a fresh venv: pip against uv, whose cache starts empty."""
    env = {**clean_env(), "UV_CACHE_DIR": str(work / "uv-cache")}
    extras = f"{ROOT}[test,postgres]"

    def pip() -> None:
        run([base_python(), "-m", "venv", work / "v-pip"], env=env)
        python = work / "v-pip" / "bin" / "python"
        run([python, "-m", "pip", "install", "-q", "-c", LOCK, "-e", extras], env=env)

    def uv() -> None:
        run([base_python(), "-m", "venv", "--without-pip", work / "v-uv"], env=env)
        python = work / "v-uv" / "bin" / "python"
        uv_pip = [sys.executable, "-m", "uv", "pip", "install", "-q", "--python", python]
        run([*uv_pip, "-c", LOCK, "--build-constraints", LOCK, "-e", extras], env=env)

    return {"pip (warm pip cache)": timed(pip), "uv, empty cache": timed(uv)}


XDIST_TESTS = os.environ.get("SUITE_PARTS_TESTS", "tests/e2e tests/test_cli.py").split()
XDIST_WORKERS = [int(n) for n in os.environ.get("SUITE_PARTS_WORKERS", "1,2").split(",")]


def xdist_part(work: Path) -> dict[str, float]:
    """``SUITE_PARTS_TESTS`` (default: the browser tests and the CLI tests) run by each number of
    processes in ``SUITE_PARTS_WORKERS`` (1: one pytest process; more: pytest-xdist workers
    grouped as scripts/test runs them); every run must pass."""
    pytest = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *XDIST_TESTS]

    def suite(workers: int) -> None:
        spread = ["-n", str(workers), "--dist", "loadgroup", "--no-loadscope-reorder"]
        options = spread if workers > 1 else []
        run([*pytest, *options, "--basetemp", work / f"n{workers}"], cwd=ROOT)

    return {
        f"{n} process{'es' if n > 1 else ''}": timed(lambda n=n: suite(n)) for n in XDIST_WORKERS
    }


APPS = int(os.environ.get("SUITE_PARTS_APPS", "10"))


def app_part(work: Path) -> dict[str, float]:
    """``APPS`` apps on one migrated SQLite file, each through its lifespan and two requests:
    routes included afresh into each app (as before ``api_router`` was shared) against
    ``create_app``; the two ways alternate so both see the same load."""
    from fastapi import FastAPI
    from fastapi.testclient import TestClient

    from forceskill.api.app import api_router, create_app
    from forceskill.settings import Settings
    from forceskill.storage.migrate import upgrade

    url = f"sqlite:///{work / 'apps.db'}"
    upgrade(url)
    settings = Settings(database_url=url, secret_key="suite-parts-" + "k" * 32)

    def own_routes() -> FastAPI:
        app = create_app(settings)
        app.router.routes[:] = [r for r in app.router.routes if r not in api_router().routes]
        lifespan = app.router.lifespan_context  # already enters the routers' lifespans once
        app.include_router(api_router.__wrapped__())  # the routers included afresh
        app.router.lifespan_context = lifespan
        return app

    def serve(make: Callable[[], FastAPI]) -> float:
        start = time.monotonic()
        app = make()
        with TestClient(app) as client:
            assert client.get("/api/v1/health").status_code == 200
            assert client.get("/api/v1/trials").status_code == 401
        app.state.engine.dispose()
        return time.monotonic() - start

    serve(own_routes), serve(lambda: create_app(settings))  # imports, first builds
    totals = {"routes built per app": 0.0, "routes shared (create_app)": 0.0}
    for _ in range(APPS):
        totals["routes built per app"] += serve(own_routes)
        totals["routes shared (create_app)"] += serve(lambda: create_app(settings))
    return totals


PARTS: dict[str, Callable[[Path], dict[str, float]]] = {
    "app": app_part,
    "xdist": xdist_part,
    "venv": venv_part,
    "toolchain": toolchain_part,
}


def main() -> None:
    """Time the chosen parts and print each way's seconds and its ratio to the first way."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default="venv,toolchain")
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    for name in args.parts.split(","):
        for round_ in range(1, args.repeat + 1):
            with tempfile.TemporaryDirectory(prefix=f"suite-{name}-") as folder:
                times = PARTS[name](Path(folder))
            baseline = next(iter(times.values()))
            print(f"{name} (round {round_}, load {os.getloadavg()[0]:.1f}):")
            for way, seconds in times.items():
                print(f"  {way:28s} {seconds:7.1f} s   old/new {baseline / seconds:5.1f}x")


if __name__ == "__main__":
    main()
