"""Trial, subject and cohort reports in a real browser on the demo's reference cohort: every
figure holds data, the cohort figures hold every trial, trainees see only their own subject."""

from __future__ import annotations

import time

import pytest
from tests.e2e.conftest import screenshot

pytestmark = pytest.mark.e2e

REFERENCE_TRIALS = 18
PAPER_WIDTH = 794  # A4 at 96 dpi, px
READY = "document.querySelector('#report-status').hidden"
FAILED = "document.querySelector('#report-status').classList.contains('error')"
EVIDENCE_DEADLINE_S = 120.0


def open_as(page, server, email: str, path: str) -> None:  # type: ignore[no-untyped-def]
    """Log in through the page the user asked for (it redirects to login and back)."""
    page.goto(server.url + path)
    page.wait_for_url("**/login**")
    page.get_by_label("Email").fill(email)
    page.get_by_label("Password").fill(server.passwords[email])
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url(f"**{path}")
    wait_for_evidence(page, server)


def wait_for_evidence(page, server) -> None:  # type: ignore[no-untyped-def]
    """Wait until the demo reference's evidence job has stored its result (a job the demo
    queues at setup and the server's worker runs within seconds of starting)."""
    deadline = time.monotonic() + EVIDENCE_DEADLINE_S
    while time.monotonic() < deadline:
        state = page.request.get(server.url + "/api/v1/reference").json()["evidence"]["state"]
        if state == "ready":
            return
        assert state == "computing", state
        time.sleep(0.2)
    raise AssertionError("the demo reference's evidence was never stored")


def wait_ready(page) -> None:  # type: ignore[no-untyped-def]
    page.wait_for_function(f"{READY} || {FAILED}", timeout=90_000)
    assert not page.evaluate(FAILED), page.locator("#report-status").inner_text()


def trial_ids(page, server) -> dict[str, dict]:  # type: ignore[no-untyped-def]
    items = page.request.get(server.url + "/api/v1/trials?page_size=200").json()["items"]
    return {t["label"]: t for t in items}


def figure_points(page, element_id: str) -> int:  # type: ignore[no-untyped-def]
    """Data points plotted in one figure (x values, box quartiles or heatmap cells)."""
    return page.evaluate(
        """(id) => (document.getElementById(id).data || []).reduce((n, t) =>
             n + ((t.x || t.q1 || t.z || []).filter((v) => v !== null).length), 0)""",
        element_id,
    )


def plotted_trials(page, element_id: str) -> set[str]:  # type: ignore[no-untyped-def]
    labels = page.evaluate(
        """(id) => document.getElementById(id).data
             .filter((t) => t.meta === 'trials').flatMap((t) => t.customdata)""",
        element_id,
    )
    return set(labels)


def test_instructor_cohort_figures_hold_every_trial(page, demo_server):
    open_as(page, demo_server, "instructor@forceskill.local", "/cohort")
    wait_ready(page)
    assert page.locator("#filter-cohort option:checked").inner_text().startswith("Reference")
    for element_id in ("fig-velocity", "fig-pc12", "fig-pc13"):
        assert len(plotted_trials(page, element_id)) == REFERENCE_TRIALS, element_id
    cohort_id = page.locator("#filter-cohort").input_value()
    report = page.request.get(f"{demo_server.url}/api/v1/figures/cohort?cohort_id={cohort_id}")
    rated = {
        expert: sum(1 for t in report.json()["trials"] if t["scores"].get(expert) is not None)
        for expert in report.json()["experts"]
    }
    boxed = page.evaluate(
        """() => document.getElementById('fig-force-score').data.reduce((acc, t) =>
             ({...acc, [t.meta.expert]: (acc[t.meta.expert] || 0) + t.meta.n_trials}), {})"""
    )
    assert boxed == rated and set(rated.values()) == {15}
    assert "15 trials" in page.locator("#agreement-hint").inner_text()
    assert page.locator("#icc-table tbody tr").count() == 6
    assert "n = 15" in page.locator("#correlation-hint").inner_text()
    assert figure_points(page, "fig-correlations") > 0
    assert page.locator("#group-tests .panel").count() == 4
    page.get_by_label("Score contours of").select_option("B")
    page.wait_for_function(
        """() => document.getElementById('fig-pc12').data
             .filter((t) => t.type === 'contour' && t.visible === true)
             .map((t) => t.meta.expert).join() === 'B'"""
    )
    screenshot(page, "cohort")
    page.set_viewport_size({"width": 768, "height": 1024})
    # Plotly re-lays out on resize; wait for the layout to settle instead of a fixed pause.
    page.wait_for_function("() => document.documentElement.scrollWidth <= window.innerWidth + 1")
    screenshot(page, "cohort-tablet")


def test_cohort_date_filter_leaves_an_empty_state(page, demo_server):
    open_as(page, demo_server, "instructor@forceskill.local", "/cohort")
    wait_ready(page)
    page.get_by_label("From", exact=True).fill("2001-01-01")
    page.get_by_label("To", exact=True).fill("2001-01-02")
    page.locator("#no-trials").wait_for(state="visible")
    assert "0 trials" in page.locator("#report-meta").inner_text()


def test_trial_report_figures_hold_data(page, demo_server):
    open_as(page, demo_server, "instructor@forceskill.local", "/trials")
    trial = trial_ids(page, demo_server)["A1"]
    page.get_by_role("link", name="A1", exact=True).click()
    page.wait_for_url(f"**/trial?id={trial['id']}")
    wait_ready(page)
    figures = page.locator(".figure-card:not([hidden]) .figure")
    ids = [figures.nth(i).get_attribute("id") for i in range(figures.count())]
    assert len(ids) == 6
    for element_id in ids:
        assert figure_points(page, element_id) > 0, element_id
    assert page.locator("#fig-force-newton").evaluate("e => e.closest('section').hidden")
    assert "not calibrated" in page.locator("#calibration-note").inner_text()
    assert "% of the time" in page.locator("#reading").inner_text()
    assert page.locator("#features-table tbody tr").count() == 6
    assert page.locator("#metrics-table tbody tr").count() == 6
    assert page.locator("#ratings li").count() == 4
    csv = page.request.get(demo_server.url + page.locator("#download-csv").get_attribute("href"))
    assert csv.ok and csv.headers["content-type"].startswith("text/csv")
    screenshot(page, "trial-report")
    page.set_viewport_size({"width": PAPER_WIDTH, "height": 1123})
    page.emulate_media(media="print")
    page.evaluate("window.dispatchEvent(new Event('beforeprint'))")
    assert page.locator("#report-actions").is_hidden()
    page.wait_for_function(  # the figures are redrawn at paper width
        """(width) => [...document.querySelectorAll('.figure .main-svg')]
             .every((svg) => svg.getBoundingClientRect().right <= width)""",
        arg=PAPER_WIDTH,
    )
    screenshot(page, "trial-report-print")


def test_subject_report_shows_learning_curve(page, demo_server):
    open_as(page, demo_server, "instructor@forceskill.local", "/trials")
    subject_id = trial_ids(page, demo_server)["A1"]["subject_id"]
    page.goto(f"{demo_server.url}/subject?id={subject_id}")
    wait_ready(page)
    assert page.locator("#subject-trials tbody tr").count() == 2
    for element_id in (
        "fig-feature-curve",
        "fig-score-curve",
        "fig-first-latest-profiles",
        "fig-first-latest-features",
    ):
        assert figure_points(page, element_id) > 0, element_id
    assert plotted_trials(page, "fig-feature-curve") == {"A1", "A2"}
    screenshot(page, "subject-report")


def test_trainee_cannot_open_another_subjects_report(page, demo_server):
    page.expected_errors.append("status of 404")
    open_as(page, demo_server, "trainee@forceskill.local", "/subject")
    wait_ready(page)
    assert page.locator("#report-title").inner_text() == "Subject DEMO-01"
    screenshot(page, "subject-own-trainee")
    page.goto(f"{demo_server.url}/subject?id=1")
    page.wait_for_function(FAILED)
    # What the trainee may not see answers as if it did not exist (issue 10 finding 16).
    assert "no subject with id 1" in page.locator("#report-status").inner_text()
    assert page.locator("#report-body").is_hidden()
    screenshot(page, "subject-forbidden")
    assert page.request.get(demo_server.url + "/api/v1/figures/subjects/1").status == 404
    assert page.request.get(demo_server.url + "/api/v1/figures/trials/1").status == 404
    page.goto(f"{demo_server.url}/trial?id=1")
    page.wait_for_function(FAILED)
    assert "no trial with id 1" in page.locator("#report-status").inner_text()
    page.goto(f"{demo_server.url}/cohort")
    page.wait_for_function(FAILED)
    assert "instructors and admins" in page.locator("#report-status").inner_text()
    assert page.get_by_role("link", name="Cohort").count() == 0


def test_the_cohort_page_asks_again_when_the_server_is_busy(page, demo_server):
    """Issue 21 row 9: a heavy report refused while the server's slots are full (503
    `heavy_reads_busy` with Retry-After, as `api/heavy.py` answers; tests/api/test_heavy_reads.py
    makes the real server refuse) is asked again after Retry-After, so the person sees the
    figures, not the error."""
    busy = '{"error":{"code":"heavy_reads_busy","message":"busy","details":{"retry_after_s":1}}}'
    refused: list[str] = []

    def refuse_twice(route) -> None:  # type: ignore[no-untyped-def]
        if len(refused) < 2:
            refused.append(route.request.url)
            route.fulfill(status=503, headers={"Retry-After": "1"}, body=busy,
                          content_type="application/json")  # fmt: skip
        else:
            route.continue_()

    page.route("**/api/v1/figures/cohort*", refuse_twice)
    page.expected_errors = ["503"]  # chromium logs each refused fetch as a console error
    open_as(page, demo_server, "instructor@forceskill.local", "/cohort")
    wait_ready(page)
    assert len(refused) == 2
    assert len(plotted_trials(page, "fig-pc12")) == REFERENCE_TRIALS
