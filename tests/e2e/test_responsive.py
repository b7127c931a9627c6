"""Issue 22 (phones): every page at 360 and 390 px wide with the demo's real data scrolls only
up and down, the Trials list with its Status in view; and the small items the trainee found:
percentile pills on one line, the Trials list's subject a link, reference trials with a date."""

from __future__ import annotations

import pytest
from tests.e2e.conftest import screenshot
from tests.e2e.test_reports import open_as, trial_ids

pytestmark = pytest.mark.e2e

ADMIN = "admin@forceskill.local"
NOT_LOADING = """[...document.querySelectorAll('[role=status]')].every((s) =>
    s.hidden || !s.textContent.startsWith('Loading'))"""
REPORT_READY = "document.getElementById('report-status').hidden"
DRAWN = "document.querySelectorAll('.figure[data-rendered]').length"
READY = {  # what shows a page holds its data (besides no status line still saying "Loading")
    "/trials": "!document.getElementById('trials-table').hidden",
    "/live": "document.getElementById('subject').options.length > 0",
    "/trial?id={trial}": f"{REPORT_READY} && {DRAWN} >= 5",
    "/subject?id={subject}": f"{REPORT_READY} && {DRAWN} >= 1",
    "/cohort": f"{REPORT_READY} && {DRAWN} >= 6",
    "/instruments": "document.querySelector('#site-header nav') !== null",
    "/robot": "document.getElementById('lab-status').hidden",
    "/admin": "document.querySelectorAll('#users-table tbody tr').length > 0",
    "/campaigns": "!document.getElementById('campaign-new').hidden",
    "/rate": "!document.getElementById('campaign-list-section').hidden",
}  # fmt: skip
WIDTH = "() => [document.documentElement.scrollWidth, document.documentElement.clientWidth]"


STATUS_RIGHT = """() => [Math.max(...[...document.querySelectorAll('#trials-table .badge')]
    .map((b) => b.getBoundingClientRect().right)), document.documentElement.clientWidth]"""


def assert_no_sideways_scroll(page, name: str) -> None:  # type: ignore[no-untyped-def]
    scroll_width, client_width = page.evaluate(WIDTH)
    assert scroll_width <= client_width, f"{name}: {scroll_width} px wide in {client_width} px"


def assert_trial_status_in_view(page) -> None:  # type: ignore[no-untyped-def]
    """The Trials list's Status shows without scrolling the table sideways."""
    status_right, client_width = page.evaluate(STATUS_RIGHT)
    assert status_right <= client_width, f"status ends at {status_right} px of {client_width}"


@pytest.mark.parametrize("width", [360, 390])
def test_every_page_fits_a_phone(page, demo_server, width: int):
    page.set_viewport_size({"width": width, "height": 844})
    page.goto(demo_server.url + "/login")
    page.locator("#login-form").wait_for()
    assert_no_sideways_scroll(page, "/login")
    open_as(page, demo_server, ADMIN, "/trials")
    a1 = trial_ids(page, demo_server)["A1"]
    for path, ready in READY.items():
        url = path.format(trial=a1["id"], subject=a1["subject_id"])
        page.goto(demo_server.url + url)
        page.wait_for_function(f"() => ({ready}) && {NOT_LOADING}", timeout=120_000)
        assert_no_sideways_scroll(page, url)
        if path == "/trials":
            assert_trial_status_in_view(page)
        screenshot(page, f"phone-{width}-{path.strip('/').split('?')[0]}")


def test_percentile_pills_stay_on_one_line(page, demo_server):
    page.set_viewport_size({"width": 390, "height": 844})
    open_as(page, demo_server, ADMIN, "/trials")
    page.goto(f"{demo_server.url}/trial?id={trial_ids(page, demo_server)['A1']['id']}")
    page.wait_for_function(REPORT_READY, timeout=120_000)
    pills = page.evaluate(
        """() => [...document.querySelectorAll('#features-table .badge')].map((b) =>
             [getComputedStyle(b).whiteSpace, b.getClientRects().length])"""
    )
    assert pills and all(pill == ["nowrap", 1] for pill in pills), pills


def test_trials_list_links_the_subject_and_dates_reference_trials(page, demo_server):
    open_as(page, demo_server, ADMIN, "/trials")
    row = page.locator("#trials-table tbody tr", has_text="A1").first
    a1 = trial_ids(page, demo_server)["A1"]
    assert a1["performed_on"] is None  # the reference cohort records no dates
    assert row.locator("td").nth(3).inner_text() == (
        f"not recorded (added {a1['created_at'][:10]})"
    )
    row.locator("td").nth(1).get_by_role("link", name=a1["subject_code"]).click()
    page.wait_for_url(f"**/subject?id={a1['subject_id']}")
    page.wait_for_function(REPORT_READY, timeout=120_000)
    assert a1["subject_code"] in page.locator("h1").inner_text()
    dated = page.locator("#subject-trials tbody tr", has_text="A1").first.locator("td").nth(1)
    assert dated.inner_text() == f"not recorded (added {a1['created_at'][:10]})"
