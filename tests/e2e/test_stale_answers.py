"""A slow old answer never replaces what the user asked for since (frontend/static/js/api.js
`newestOnly`): the trials list under a changed filter, and the live page's alarm after the
subject was switched. Each test holds the older reply with a Playwright route until the newer
one is shown, then releases it."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect
from tests.browser import release
from tests.e2e.live_support import api
from tests.e2e.test_shell import login

pytestmark = pytest.mark.e2e

INSTRUCTOR = "instructor@forceskill.local"


def test_an_unfiltered_trials_answer_arriving_late_does_not_replace_the_filtered_one(
    page, demo_server
):
    login(page, demo_server, INSTRUCTOR)
    info = page.locator("#page-info")
    expect(info).to_contain_text("trials")

    def total(query: str) -> int:
        return api(page, "GET", f"/trials?page_size=1{query}").json()["total"]

    cohorts = page.locator("#filter-cohort option").all()[1:]
    values = [option.get_attribute("value") for option in cohorts]
    cohort = next(c for c in values if total(f"&cohort_id={c}") != total(""))  # changes the list
    page.select_option("#filter-cohort", cohort)
    expect(info).to_contain_text(f" · {total(f'&cohort_id={cohort}')} trials")
    filtered = info.inner_text()
    held = []  # the unfiltered list, answered only after the filtered one

    def hold_unfiltered(route) -> None:  # type: ignore[no-untyped-def]
        if "cohort_id=" in route.request.url:
            route.continue_()
        else:
            held.append(route)

    page.route("**/api/v1/trials?*", hold_unfiltered)
    page.select_option("#filter-cohort", "")  # all cohorts: held
    with page.expect_response(lambda r: f"cohort_id={cohort}" in r.url):
        page.select_option("#filter-cohort", cohort)  # back to the cohort: answered
    assert held, "the unfiltered list was not held"
    release(page, held[0])
    assert info.inner_text() == filtered


def test_the_alarm_shown_is_the_last_chosen_subjects(page, demo_server):
    login(page, demo_server, INSTRUCTOR)
    page.goto(demo_server.url + "/live")
    options = page.locator("#subject option")
    expect(options.nth(1)).to_be_attached()
    first, second = (int(options.nth(i).get_attribute("value")) for i in (0, 1))
    alarms = {first: 7.5, second: 3.5}
    before = {s: api(page, "GET", f"/subjects/{s}").json()["force_alarm_n"] for s in alarms}
    held = []  # the first subject's answer, released after the second one's is shown

    def hold_first(route) -> None:  # type: ignore[no-untyped-def]
        held.append(route)

    try:
        for subject, alarm in alarms.items():
            api(page, "PATCH", f"/subjects/{subject}", {"force_alarm_n": alarm})
        page.select_option("#subject", str(second))
        expect(page.locator("#alarm")).to_have_value("3.5")
        page.route(f"**/api/v1/subjects/{first}", hold_first)
        page.select_option("#subject", str(first))  # its answer is held
        page.select_option("#subject", str(second))  # answered: 3.5
        expect(page.locator("#alarm")).to_have_value("3.5")
        assert held, "the first subject's answer was not held"
        release(page, held[0])
        assert page.locator("#alarm").input_value() == "3.5"
        assert page.evaluate("() => window.forceskillLive.alarm") == 3.5
    finally:
        for subject, alarm in before.items():
            api(page, "PATCH", f"/subjects/{subject}", {"force_alarm_n": alarm})
