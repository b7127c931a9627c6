"""The assessment in a real browser: one answer per expert with its interval where the
evidence holds or the plain-words sentence, the trainee-facing reading, readable features and
proficiency on the subject page."""

from __future__ import annotations

import pytest
from tests.e2e.conftest import screenshot
from tests.e2e.test_reports import open_as, trial_ids, wait_ready

pytestmark = pytest.mark.e2e


def test_trial_report_shows_one_answer_per_expert_or_the_sentence(page, demo_server):
    open_as(page, demo_server, "instructor@forceskill.local", "/trials")
    trial = trial_ids(page, demo_server)["C2"]
    page.goto(f"{demo_server.url}/trial?id={trial['id']}")
    wait_ready(page)
    page.locator("#expert-predictions summary").click()  # each expert's answer is folded
    rows = page.locator("#predictions-table tbody tr")
    assert rows.count() == 5  # A-D and the consensus
    cells = {rows.nth(i).locator("th").inner_text(): rows.nth(i).inner_text() for i in range(5)}
    assert set(cells) == {"A", "B", "C", "D", "consensus"}
    # on the demo reference only the consensus is reliable (Holm-corrected p below 0.05)
    assert "force does not predict expert C's scores better than their average yet" in cells["C"]
    assert "% CV+ interval" in cells["consensus"]
    markers = page.evaluate(
        "() => document.getElementById('fig-predictions').data.map((t) => t.customdata[0][0])"
    )
    assert markers == ["consensus", "consensus"]  # its score and, beside it, the average's
    reading = page.locator("#reading").inner_text()
    assert "You held your working force" in reading and "the surgeons' every" in reading
    assert "could not settle on one description" in reading
    features = page.locator("#features-table tbody").inner_text()
    assert "higher: force drops and rises suddenly more often" in features
    assert "2 surgeon trials in the reference" in page.locator("#surgeon-range-note").inner_text()
    screenshot(page, "trial-report-assessment")


def test_subject_report_lists_proficiency_per_measure(page, demo_server):
    open_as(page, demo_server, "instructor@forceskill.local", "/trials")
    subject_id = trial_ids(page, demo_server)["D1"]["subject_id"]
    page.goto(f"{demo_server.url}/subject?id={subject_id}")
    wait_ready(page)
    items = page.locator("#proficiency li")
    assert items.count() == 6  # every feature (proficiency by score is the cohort's criterion)
    assert "Smoothness" in page.locator("#proficiency").inner_text()
    assert "thin yardstick" in page.locator("#surgeon-range-note").inner_text()
    assert "smoothness" in page.locator("#subject-trials thead").inner_text().lower()
    assert page.locator("#subject-trials tbody tr").first.locator("td").count() == 9
    screenshot(page, "subject-report-proficiency")
