"""The live cutting page in a real browser: a trainee records 12 emulated incisions, watches the
trace grow and stay bounded, gets feedback per incision and lands on the fitted trial report
(on a demo whose emulator streams 8 times faster than real time: nothing here waits on a
person)."""

from __future__ import annotations

import pytest
from tests.e2e.conftest import screenshot
from tests.e2e.test_shell import login

pytestmark = pytest.mark.e2e

POINTS = "() => window.forceskillLive ? window.forceskillLive.t.length : 0"
PLOTTED = "() => document.getElementById('live-plot').data[0].x.length"


@pytest.mark.timeout(420)
def test_trainee_records_a_trial_live_and_sees_its_report(page, fast_demo_server):
    login(page, fast_demo_server, "trainee@forceskill.local")
    page.goto(fast_demo_server.url + "/live")
    page.wait_for_selector("#port option[value='emulator']", state="attached")
    page.select_option("#port", "emulator")
    page.get_by_role("button", name="Start trial").click()
    page.wait_for_function("() => document.getElementById('live-plot').data", timeout=30_000)

    page.wait_for_function(f"({POINTS})() > 30", timeout=30_000)
    first = page.evaluate(PLOTTED)
    page.wait_for_function(f"() => ({PLOTTED})() > {first}", timeout=30_000)
    assert page.evaluate(PLOTTED) > first  # the trace grows
    assert page.locator("#connection").inner_text().startswith("Live")
    assert page.locator("#rate").inner_text() != "–"

    page.wait_for_selector(".incision[data-index='6']", timeout=120_000)
    screenshot(page, "live")
    bounded = page.evaluate(POINTS)
    # 10 s at 30 Hz: the rolling window never holds much more than 300 samples
    assert 0 < bounded <= 330
    steadiness = page.locator(".incision[data-index='1'] dd").nth(2).inner_text()
    assert "percentile" in steadiness

    page.wait_for_url("**/trial?id=*", timeout=180_000)
    page.wait_for_selector("#report-body", state="visible", timeout=60_000)
    page.wait_for_function(
        "() => document.querySelectorAll('.js-plotly-plot').length >= 5", timeout=60_000
    )
    plots = page.evaluate(
        "() => [...document.querySelectorAll('.js-plotly-plot')]"
        ".map(p => p.data.reduce((n, t) => n + ((t.x || t.y || []).length), 0))"
    )
    assert all(n > 0 for n in plots), plots
    assert "12 incisions" in page.locator("body").inner_text()
    screenshot(page, "live-report")


def test_an_instructor_can_pick_a_subject_beyond_the_first_page_of_subjects(page, demo_server):
    """The subject list follows next_after: a subject on a second page is offered too (the
    server's answer is given a cursor and a second page here, so no rows are added)."""
    later = {"id": 10**6, "code": "ON-PAGE-2", "cohort_id": 1, "role": "student"}

    def subjects(route):  # type: ignore[no-untyped-def]
        if "after=" in route.request.url:
            assert "after=CURSOR" in route.request.url
            body = {"items": [later], "total": 1, "page": 1, "page_size": 500}
            route.fulfill(json=body | {"next_after": None})
        else:
            route.fulfill(json=route.fetch().json() | {"next_after": "CURSOR"})

    page.route("**/api/v1/subjects?*", subjects)
    login(page, demo_server, "instructor@forceskill.local")
    page.goto(demo_server.url + "/live")
    page.wait_for_selector("#subject option:text('ON-PAGE-2')", state="attached")
    assert page.locator("#subject option:text('DEMO-01')").count() == 1
