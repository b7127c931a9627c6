"""Cohorts of 10,000 trials and scale-out (issue 13), one run, ratios against a same-run baseline.

Run: ``python3 benchmarks/scale.py [--sizes 1000 10000] [--repeats 3] [--database URL]
[--skip-cohort] [--skip-lists] [--skip-trial-report] [--skip-live] [--skip-ingest]``.

On one fresh database (a temporary SQLite file unless ``--database`` names an empty one) the
18-trial reference cohort is imported and fitted: the baseline. Then a synthetic cohort of
each size is bulk-inserted (`tests.synthetic_cohort`: copies of the reference fits, jittered,
with ratings). Through the API in process (FastAPI's test client, an admin token):

- cohort figures (``GET /api/v1/figures/cohort``) and cohort analytics
  (``GET /api/v1/analytics/cohort``) of each cohort against the reference cohort's; goals:
  at most 3x at 1,000 trials and at 10,000 (issue 28);
- the trials list of each cohort, 50 a page: its last page by keyset (``after``) and by offset
  (``page``) against its first page (keyset should stay flat);
- the report of one reference trial (``GET /api/v1/figures/trials/{id}``) after each cohort was
  added, alternating with the same report on a second site that holds only the 18 trials (it
  should stay flat: a trial's report reads nothing of the cohort).

Each time is the median of ``--repeats`` calls after one warm-up call; a cohort's calls
alternate with the reference cohort's, so its ratio is against a baseline measured alongside
(the first baseline lines are the times before any synthetic trial was stored). Then the live
latency (`benchmarks/scale_live.py`) and the durable ingest (`benchmarks/scale_ingest.py`) parts run
when those scripts exist (both need PostgreSQL and Redis on 127.0.0.1). Times depend on the
machine and its load; the ratios are what this run measured.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the synthetic cohort generator lives with the tests

from fastapi.testclient import TestClient  # noqa: E402
from sqlalchemy import select  # noqa: E402
from tests.synthetic_cohort import add_synthetic_cohort  # noqa: E402

from forceskill.api.app import create_app  # noqa: E402
from forceskill.services.accounts import users  # noqa: E402
from forceskill.services.accounts.access import ROLE_SCOPES, Principal  # noqa: E402
from forceskill.services.accounts.security import hash_password  # noqa: E402
from forceskill.services.assessment.fitting import fit_unfitted  # noqa: E402
from forceskill.services.assessment.reference_cohort import import_reference  # noqa: E402
from forceskill.settings import Settings  # noqa: E402
from forceskill.storage.engine import transaction  # noqa: E402
from forceskill.storage.migrate import upgrade  # noqa: E402
from forceskill.storage.models import Trial, User, UserRole  # noqa: E402

GOALS = {1000: 3.0, 10000: 3.0}  # cohort size -> largest ratio against the 18-trial cohort
FLAT = 1.5  # the largest ratio a read that should not grow with the cohort may show


def _median_time(call: Callable[[], Any], repeats: int) -> float:
    """Median wall time (s) of `call` over `repeats` runs after one warm-up."""
    call()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def _paired_times(
    baseline: Callable[[], Any], call: Callable[[], Any], repeats: int
) -> tuple[float, float]:
    """Median times of `baseline` and `call`, run alternately (so a change of the machine's
    load weighs on both alike), each after one warm-up."""
    baseline()
    call()
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeats):
        for measured, which in ((baseline, 0), (call, 1)):
            start = time.perf_counter()
            measured()
            times[which].append(time.perf_counter() - start)
    return statistics.median(times[0]), statistics.median(times[1])


def _get(client: TestClient, path: str) -> Callable[[], None]:
    """A call GETting `path`, raising on anything but 200."""

    def call() -> None:
        response = client.get(path)
        if response.status_code != 200:
            raise RuntimeError(f"GET {path}: {response.status_code} {response.text[:300]}")

    return call


def _seed(app: Any) -> tuple[str, int, int]:
    """Reference cohort imported and fitted, an admin and their token; returns
    (token, reference cohort id, one reference trial id)."""
    with transaction(app.state.session_factory) as session:
        summary = import_reference(session, None, reference_force_n=10.0)
        fit_unfitted(session)
        admin = User(
            email="bench@scale.local",
            display_name="bench",
            role=UserRole.ADMIN,
            password_hash=hash_password("benchmark password 1"),
        )
        session.add(admin)
        session.flush()
        principal = Principal(user=admin, scopes=ROLE_SCOPES[UserRole.ADMIN], via="session")
        token = users.create_token(
            session, app.state.secret_key, principal, name="bench", scopes=["read"]
        ).token
        trial_id = session.scalar(select(Trial.id).where(Trial.label == "B"))
        assert trial_id is not None
        return token, summary.cohort_id, trial_id


def _last_cursor(client: TestClient, path: str) -> str:
    """The ``after`` cursor of a list's last page, found by following every page once."""
    page, cursor = client.get(path).json(), ""
    while page["next_after"] is not None:
        cursor = page["next_after"]
        page = client.get(f"{path}&after={cursor}").json()
    return cursor


def _list_lines(client: TestClient, cohort_id: int, size: int, repeats: int) -> list[str]:
    """The trials list's last page by keyset and by offset, each against its first page."""
    path = f"/api/v1/trials?cohort_id={cohort_id}&page_size=50"
    first = _get(client, path)
    last_page = -(-size // 50)
    lines = []
    for how, last in (
        ("keyset", _get(client, f"{path}&after={_last_cursor(client, path)}")),
        ("offset", _get(client, f"{path}&page={last_page}")),
    ):
        baseline, seconds = _paired_times(first, last, repeats)
        lines.append(
            f"  trials list page {last_page:>4} by {how}: {seconds:8.4f} s  (page 1 alongside: "
            f"{baseline:.4f} s)  ratio {seconds / baseline:6.2f}x  ({_flat(seconds / baseline)})"
        )
    return lines


def _ratio_line(name: str, size: int, seconds: float, baseline: float) -> str:
    """One printed line: time, the paired baseline, their ratio and whether the goal is met."""
    ratio = seconds / baseline
    goal = GOALS.get(size)
    verdict = f"goal <= {goal:g}x: {'met' if ratio <= goal else 'NOT met'}" if goal else "no goal"
    return (
        f"  {name:<18} {size:>6} trials: {seconds:8.3f} s  (18 trials alongside: "
        f"{baseline:.3f} s)  ratio {ratio:6.2f}x  ({verdict})"
    )


def _flat(ratio: float) -> str:
    """The verdict on a read that should stay flat in cohort size."""
    return f"goal flat, <= {FLAT:g}x: {'met' if ratio <= FLAT else 'NOT met'}"


def _run_optional(script: str, function: str) -> None:
    """Run `function` of `benchmarks/<script>.py` if that script exists, printing its dict."""
    path = ROOT / "benchmarks" / f"{script}.py"
    if not path.exists():
        print(f"{script}: benchmarks/{script}.py does not exist, skipped")
        return
    spec = importlib.util.spec_from_file_location(script, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    print(f"{script}.{function}():")
    for key, value in getattr(module, function)().items():
        print(f"  {key}: {value}")


def _cohort_parts(args: argparse.Namespace, folder: Path) -> None:
    """The cohort figures and analytics, the trials lists and the trial report, on databases
    in `folder` (the synthetic one, unless ``--database`` names another, and a site of 18)."""
    url = args.database or f"sqlite:///{folder / 'scale.db'}"
    upgrade(url)
    settings = Settings(database_url=url, secret_key="benchmark-secret-" + "x" * 32)
    app = create_app(settings)
    token, reference_cohort, trial_id = _seed(app)
    client = TestClient(app)
    client.headers["Authorization"] = f"Bearer {token}"
    figures = "/api/v1/figures/cohort?cohort_id={}"
    analytics = "/api/v1/analytics/cohort?cohort_id={}"
    report = f"/api/v1/figures/trials/{trial_id}"
    # A second site that keeps only the 18 trials: the trial report's paired baseline.
    small_url = f"sqlite:///{folder / 'small.db'}"
    upgrade(small_url)
    small_app = create_app(Settings(database_url=small_url, secret_key=settings.secret_key))
    small_token, _, small_trial = _seed(small_app)
    small = TestClient(small_app)
    small.headers["Authorization"] = f"Bearer {small_token}"
    small_report = _get(small, f"/api/v1/figures/trials/{small_trial}")
    base: dict[str, float] = {}
    if not args.skip_cohort:
        base["figures"] = _median_time(_get(client, figures.format(reference_cohort)), args.repeats)
        base["analytics"] = _median_time(
            _get(client, analytics.format(reference_cohort)), args.repeats
        )
    if not args.skip_trial_report:
        base["report"] = _median_time(_get(client, report), args.repeats)
    print(f"database: {url.split('://')[0]}; baseline: the 18-trial reference cohort")
    for name, seconds in base.items():
        print(f"  {name:<18}     18 trials: {seconds:8.3f} s")
    stored = 18
    for size in args.sizes:
        start = time.perf_counter()
        with transaction(app.state.session_factory) as session:
            cohort = add_synthetic_cohort(session, size, name=f"Synthetic {size}", seed=size)
        stored += size
        print(f"inserted {size} synthetic fitted trials in {time.perf_counter() - start:.1f} s")
        if not args.skip_cohort:
            for name, path in (("cohort figures", figures), ("cohort analytics", analytics)):
                baseline, seconds = _paired_times(
                    _get(client, path.format(reference_cohort)),
                    _get(client, path.format(cohort.cohort_id)),
                    args.repeats,
                )
                print(_ratio_line(name, size, seconds, baseline))
        if not args.skip_lists:
            for line in _list_lines(client, cohort.cohort_id, size, args.repeats):
                print(line)
        if not args.skip_trial_report:
            baseline, seconds = _paired_times(small_report, _get(client, report), args.repeats)
            print(
                f"  trial report with {stored:>6} trials stored: {seconds:8.3f} s  (a site of "
                f"18 alongside: {baseline:.3f} s)  ratio {seconds / baseline:6.2f}x "
                f"({_flat(seconds / baseline)})"
            )
    client.close()
    small.close()
    for each in (app, small_app):
        each.state.heavy_reads.close()
        each.state.engine.dispose()


def main() -> None:
    """Parse the flags, run the chosen parts, print their numbers."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--database", help="an empty database URL (default: a temporary SQLite)")
    parser.add_argument("--skip-cohort", action="store_true")
    parser.add_argument("--skip-lists", action="store_true")
    parser.add_argument("--skip-trial-report", action="store_true")
    parser.add_argument("--skip-live", action="store_true")
    parser.add_argument("--skip-ingest", action="store_true")
    args = parser.parse_args()
    if not all(1 <= n <= 100_000 for n in args.sizes) or not 1 <= args.repeats <= 20:
        parser.error("sizes must be 1-100,000 trials and repeats 1-20")

    if not (args.skip_cohort and args.skip_lists and args.skip_trial_report):
        with tempfile.TemporaryDirectory(prefix="scale-") as folder:  # ~200 MB at 10,000 trials
            _cohort_parts(args, Path(folder))
    if not args.skip_live:
        _run_optional("scale_live", "measure_live_latency")
    if not args.skip_ingest:
        _run_optional("scale_ingest", "measure_scale_ingest")


if __name__ == "__main__":
    main()
