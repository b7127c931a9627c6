"""Issue 22 (4, 5) in a real browser on the demo's reference cohort: the trial report and the
subject page state one surgeons' range, in the same words, and judge the same trial alike; the
trial report heads its predictions with the consensus and its interval only where it holds,
with every expert's own answer folded below and the reason for a missing score in words."""

from __future__ import annotations

import pytest
from tests.e2e.conftest import screenshot
from tests.e2e.test_reports import open_as, trial_ids, wait_ready

from forceskill.views.reading import prediction_headline

pytestmark = pytest.mark.e2e

INSTRUCTOR = "instructor@forceskill.local"


def _open_trial(page, server, label: str) -> dict:  # type: ignore[no-untyped-def]
    """Open a reference trial's report and return the API answer behind it."""
    trial = trial_ids(page, server)[label]
    page.goto(f"{server.url}/trial?id={trial['id']}")
    wait_ready(page)
    return page.request.get(f"{server.url}/api/v1/figures/trials/{trial['id']}").json()


def _feature_row(page, feature: str) -> list[str]:  # type: ignore[no-untyped-def]
    row = page.locator("#features-table tbody tr").filter(has_text=feature).first
    return [row.locator("td").nth(i).inner_text() for i in range(4)]


def test_the_trial_report_and_the_subject_page_state_one_range(page, demo_server):
    open_as(page, demo_server, INSTRUCTOR, "/trials")
    report = _open_trial(page, demo_server, "D2")
    abruptness = report["surgeon_ranges"]["abruptness"]
    statement = abruptness["statement"]
    assert "2 surgeon trials" in statement and "thin yardstick" in statement
    assert page.locator("#surgeon-range-note").inner_text() == statement
    _, percentile, shown_range, within = _feature_row(page, "Abruptness")
    assert shown_range == f"{abruptness['low']:.2f} to {abruptness['high']:.2f}"
    assert "away from the surgeons" in percentile and within.startswith("no, above")
    screenshot(page, "trial-surgeon-range")

    page.goto(f"{demo_server.url}/subject?id={report['subject_id']}")
    wait_ready(page)
    assert page.locator("#surgeon-range-note").inner_text() == statement
    sentence = page.locator("#proficiency li").filter(has_text="on Abruptness").inner_text()
    # D1 lies inside the range, D2 (0.48) beyond its high end: one of two, as the trial says.
    assert sentence.startswith("Not yet proficient on Abruptness: 1 of 2 trials inside the")
    assert sentence.endswith("inside the surgeons' range; proficiency needs two consecutive ones.")
    assert "2 SD" not in page.locator("#report-body").inner_text()
    screenshot(page, "subject-surgeon-range")


def test_the_consensus_heads_the_predictions_only_where_it_holds(page, demo_server):
    open_as(page, demo_server, INSTRUCTOR, "/trials")
    report = _open_trial(page, demo_server, "A1")
    consensus = report["predictions"]["consensus"]
    headline = page.locator("#prediction-headline-sentence").inner_text()
    assert headline == report["prediction_headline"]["sentence"]
    assert f"interval {consensus['low']:.1f} to {consensus['high']:.1f}" in headline
    assert (
        "for always guessing the average"
        in page.locator("#prediction-headline-detail").inner_text()
    )
    folded = page.locator("#expert-predictions")
    assert folded.evaluate("e => e.open") is False
    assert page.locator("#predictions-table").is_hidden()
    folded.locator("summary").click()
    assert page.locator("#predictions-table").is_visible()
    assert (
        "Force does not predict the score of expert C"
        in page.locator("#expert-answers-note").inner_text()
    )
    row_c = page.locator("#predictions-table tbody tr").filter(has_text="force does not predict")
    assert row_c.count() == 1
    screenshot(page, "trial-prediction-headline")

    _open_trial(page, demo_server, "SB")  # a surgeon trial beyond the rated trials' span
    assert (
        page.locator("#prediction-headline-sentence").inner_text() == "No predicted score is shown."
    )
    detail = page.locator("#prediction-headline-detail").inner_text()
    assert detail.startswith("Why: ") and "extrapolation" in detail


def test_a_consensus_that_does_not_beat_its_baseline_is_collapsed_with_the_reason(
    page, demo_server
):  # type: ignore[no-untyped-def]
    """The demo's consensus beats its baseline; the page is shown the server's own headline for
    the same answers with the consensus not beating it (as on a reference where it does not)."""
    open_as(page, demo_server, INSTRUCTOR, "/trials")
    trial = trial_ids(page, demo_server)["A1"]
    worse = (
        "force does not predict the experts' consensus score on this reference "
        "(error 0.80 vs 0.70 for always guessing the average)"
    )

    def answer_without_headline(route) -> None:  # type: ignore[no-untyped-def]
        body = route.fetch().json()
        body["predictions"]["consensus"] |= {"beats_baseline": False, "statement": worse}
        body["prediction_headline"] = prediction_headline(body["predictions"])
        route.fulfill(json=body)

    page.route(f"**/api/v1/figures/trials/{trial['id']}", answer_without_headline)
    page.goto(f"{demo_server.url}/trial?id={trial['id']}")
    wait_ready(page)
    assert (
        page.locator("#prediction-headline-sentence").inner_text() == "No predicted score is shown."
    )
    assert page.locator("#prediction-headline-detail").inner_text() == f"Why: {worse}."
    assert page.locator("#expert-predictions").evaluate("e => e.open") is False
