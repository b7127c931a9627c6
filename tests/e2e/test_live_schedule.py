"""The live page obeys the trial's feedback schedule, in a real browser with the emulated scalpel
at human speed (the page tares by itself after its countdown): under "none" no force number, bar,
trace, card or tone appears while the trial records, and no sample reaches the page; under
"bandwidth" the force and the cards appear only outside the band."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from tests.e2e.live_support import api, stop_live_sessions
from tests.e2e.test_shell import login

from forceskill.services.demo import DEMO_COHORT

pytestmark = pytest.mark.e2e

INSTRUCTOR = "instructor@forceskill.local"
TRAINEE = "trainee@forceskill.local"
ALARM_N = 4.7  # the replayed reference trial E peaks at 4.3-5.75 N: some cuts above, some not
EDGE_N = 0.05  # peaks this close to the band's edges are not judged (live and stored may differ)
LIVE = "window.forceskillLive"
FORCE_SHOWN = "document.getElementById('force-now').textContent !== '–'"
CARD_INDICES = "() => [...document.querySelectorAll('.incision')].map(c => Number(c.dataset.index))"


@pytest.fixture
def instructor(browser, demo_server) -> Iterator[object]:  # type: ignore[no-untyped-def]
    """A second browser, the instructor's, to set the schedule."""
    context = browser.new_context()
    page = context.new_page()
    login(page, demo_server, INSTRUCTOR)
    yield page
    context.close()


def _start_trial(page, demo_server) -> int:  # type: ignore[no-untyped-def]
    """Start a trial on the emulated scalpel from the trainee's Live page; its id."""
    page.goto(demo_server.url + "/live")
    page.wait_for_selector("#port option[value='emulator']", state="attached")
    page.select_option("#port", "emulator")
    page.get_by_role("button", name="Start trial").click()
    page.wait_for_function(f"() => {LIVE}.trial && {LIVE}.trial.id")
    return page.evaluate(f"() => {LIVE}.trial.id")


def _subject_id(page) -> int:  # type: ignore[no-untyped-def]
    return api(page, "GET", "/auth/status").json()["user"]["subject_id"]


@pytest.mark.timeout(300)
def test_under_none_the_live_page_shows_no_force_while_the_trial_records(
    page, instructor, demo_server
):
    login(page, demo_server, TRAINEE)
    subject = _subject_id(page)
    schedule = f"/progression/subjects/{subject}/schedule"
    assert api(instructor, "PUT", schedule, {"kind": "none"}).ok
    trial_id = None
    try:
        trial_id = _start_trial(page, demo_server)
        # the trial records: the page tares after its countdown and the incisions arrive
        page.wait_for_function(f"() => {LIVE}.incisionCount >= 2", timeout=120_000)
        notice = page.locator("#feedback-schedule").inner_text()
        assert notice == "Feedback during this trial: none."
        assert page.locator("#connection").inner_text().startswith("Live")
        for hidden in ("#force-meter", "#live-plot", "#sound-toggle", "#incisions-card"):
            assert page.locator(hidden).is_hidden(), hidden
        assert page.locator("#force-now").text_content() == "–"
        assert page.locator(".incision").count() == 0
        assert page.locator("#sound-toggle").get_attribute("data-beeps") == "0"
        received = page.evaluate(f"() => {LIVE}.received")
        assert "samples" not in received and received["streaming"] > 30, received
        assert page.evaluate(f"() => {LIVE}.t.length") == 0
        assert page.evaluate("() => document.getElementById('live-plot').data[0].x.length") == 0
        assert page.locator("#show-force").is_hidden()  # not for the trainee

        # the instructor watching the same trial still gets the force, once they ask to see it
        instructor.goto(f"{demo_server.url}/live?trial={trial_id}")
        instructor.wait_for_function(f"() => ({LIVE}.received.samples || 0) > 0")
        assert instructor.locator("#force-meter").is_hidden()  # the page obeys the schedule
        instructor.locator("#show-force").click()
        instructor.wait_for_function(f"() => {FORCE_SHOWN}")
        assert instructor.locator("#force-meter").is_visible()
    finally:
        if trial_id is not None:
            stop_live_sessions(page, trial_id)
        api(instructor, "PUT", schedule, {"kind": None})


@pytest.mark.timeout(300)
def test_under_bandwidth_feedback_appears_only_outside_the_band(page, instructor, demo_server):
    login(page, demo_server, TRAINEE)
    subject = _subject_id(page)
    schedule = f"/progression/subjects/{subject}/schedule"
    before = api(instructor, "GET", f"/subjects/{subject}").json()["force_alarm_n"]
    assert api(instructor, "PATCH", f"/subjects/{subject}", {"force_alarm_n": ALARM_N}).ok
    assert api(instructor, "PUT", schedule, {"kind": "bandwidth"}).ok
    trial_id = None
    try:
        trial_id = _start_trial(page, demo_server)
        page.wait_for_function(f"() => {LIVE}.incisionCount >= 4", timeout=120_000)
        band = page.evaluate(f"() => {LIVE}.schedule.band")
        assert band["high"] == pytest.approx(ALARM_N)
        shown = page.evaluate(f"() => {LIVE}.shown")
        # the force was drawn, and only above the band; the rest of the time it was hidden
        assert shown["points"] > 0 and shown["hidden"] > 0, shown
        assert shown["lowest"] > band["high"]
        page.wait_for_selector("#force-meter[data-level='quiet']")
        assert "above the band" in page.locator("#meter-state").inner_text()
        feedback = api(page, "GET", f"/trials/{trial_id}/incisions/feedback").json()
        judged = [
            f for f in feedback[:4]
            if min(abs(f["peak_n"] - band["low"]), abs(f["peak_n"] - band["high"])) > EDGE_N
        ]  # fmt: skip
        outside = {f["index"] for f in judged if not band["low"] <= f["peak_n"] <= band["high"]}
        cards = set(page.evaluate(CARD_INDICES))
        assert outside and len(outside) < len(judged), (judged, band)  # both kinds were cut
        assert {f["index"] for f in judged} & cards == outside
    finally:
        if trial_id is not None:
            stop_live_sessions(page, trial_id)
        api(instructor, "PUT", schedule, {"kind": None})
        api(instructor, "PATCH", f"/subjects/{subject}", {"force_alarm_n": before})


def test_an_instructor_sets_the_cohort_and_subject_schedule_on_the_cohort_page(page, demo_server):
    login(page, demo_server, INSTRUCTOR)
    page.goto(demo_server.url + "/cohort")
    page.wait_for_selector(f"#filter-cohort option:text('{DEMO_COHORT}')", state="attached")
    page.select_option("#filter-cohort", label=DEMO_COHORT)
    cohort_id = page.locator("#filter-cohort").input_value()
    page.wait_for_function(
        "(id) => document.getElementById('schedule-form') && "
        "document.getElementById('schedule-form').dataset.cohort === id",
        arg=cohort_id,
    )
    subject_id = page.locator("#schedule-subject").input_value()
    try:
        page.select_option("#schedule-kind", "faded")
        page.fill("#schedule-retention", "10")
        page.select_option("#schedule-override", "bandwidth")
        page.get_by_role("button", name="Save schedule").click()
        page.wait_for_selector("#schedule-status:text('Saved')")
        cohort = api(page, "GET", f"/progression/cohorts/{cohort_id}/schedule").json()
        assert (cohort["kind"], cohort["retention_days"]) == ("faded", 10)
        subject = api(page, "GET", f"/progression/subjects/{subject_id}/schedule").json()
        assert (subject["override"], subject["source"]) == ("bandwidth", "subject")
    finally:
        api(page, "PUT", f"/progression/cohorts/{cohort_id}/schedule", {"kind": "continuous"})
        api(page, "PUT", f"/progression/subjects/{subject_id}/schedule", {"kind": None})


def test_the_trial_report_says_which_feedback_the_trial_was_recorded_under(page, demo_server):
    login(page, demo_server, INSTRUCTOR)
    items = api(page, "GET", "/trials?page_size=200").json()["items"]
    trial = next(t for t in items if t["label"] == "E")  # a reference trial, stored before
    page.goto(f"{demo_server.url}/trial?id={trial['id']}")
    page.wait_for_selector("#feedback-note:not([hidden])", timeout=90_000)
    assert page.locator("#feedback-note").inner_text() == (
        "Feedback during this trial: continuous (recorded before schedules were stored)."
    )
