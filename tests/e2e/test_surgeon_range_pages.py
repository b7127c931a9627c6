"""Issues 22 (4, 5) and 23 (2, 4) in a real browser on the demo's reference cohort: the trial
report and the subject page state one surgeons' range, in the same words; the site's standard
says it cannot be set from two surgeons and shows distances only; the trial report heads its
predictions with the consensus and its interval only where the evidence holds, with every
expert's own answer folded below and, for a target force does not predict, the sentence."""

from __future__ import annotations

import re

import pytest
from tests.e2e.conftest import screenshot
from tests.e2e.test_reports import open_as, trial_ids, wait_ready

from forceskill.analysis.evidence import not_reliable_sentence
from forceskill.views.reading import expert_answers_note, prediction_headline

pytestmark = pytest.mark.e2e

INSTRUCTOR = "instructor@forceskill.local"
COMPUTING = "the evidence of this version is being computed (40 %)"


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
    _, percentile, shown_range, standard = _feature_row(page, "Abruptness")
    assert shown_range == f"{abruptness['low']:.2f} to {abruptness['high']:.2f}"
    assert "away from the surgeons" in percentile
    # two surgeons are too few for the site's standard: it says so and shows distances only
    assert "cannot be set yet" in page.locator("#standard-note").inner_text()
    assert standard.startswith("distance from the surgeons' mean: +")
    screenshot(page, "trial-surgeon-range")

    page.goto(f"{demo_server.url}/subject?id={report['subject_id']}")
    wait_ready(page)
    assert page.locator("#surgeon-range-note").inner_text() == statement
    sentence = page.locator("#proficiency li").filter(has_text="on Abruptness").inner_text()
    # two surgeons set no standard: no verdict; D1 lies inside the range, D2 (0.48) beyond its
    # high end: one of two, as the trial says.
    assert sentence.startswith(
        "Proficiency on Abruptness cannot be judged yet: the site's proficiency standard needs "
        "at least 15 expert trials, there are 2."
    )
    assert sentence.endswith(
        "1 of 2 trials lie inside the surgeons' range, which describes their trials and is no "
        "standard."
    )
    assert "2 SD" not in page.locator("#report-body").inner_text()
    screenshot(page, "subject-surgeon-range")


def test_the_consensus_heads_the_predictions_and_an_unreliable_expert_gets_words_only(
    page, demo_server
):  # type: ignore[no-untyped-def]
    """Issue 23 (2): on the demo reference the consensus' Holm-corrected p is below 0.05 and
    expert A's is not: the consensus heads with its CV+ interval beside the average's; A gets
    the plain-words sentence with its p and no number, in the table and in the figure."""
    open_as(page, demo_server, INSTRUCTOR, "/trials")
    report = _open_trial(page, demo_server, "A1")
    consensus = report["predictions"]["targets"]["consensus"]
    expert_a = report["predictions"]["targets"]["A"]
    assert consensus["reliable"] is True and expert_a["reliable"] is False
    headline = page.locator("#prediction-headline-sentence").inner_text()
    assert headline == report["prediction_headline"]["sentence"]
    assert f"CV+ interval {consensus['low']:.1f} to {consensus['high']:.1f}" in headline
    assert "always guessing the average" in headline
    detail = page.locator("#prediction-headline-detail").inner_text()
    assert "after Holm's correction" in detail
    folded = page.locator("#expert-predictions")
    assert folded.evaluate("e => e.open") is False
    folded.locator("summary").click()
    note = page.locator("#expert-answers-note").inner_text()
    sentence = "Force does not predict expert A's scores better than their average yet"
    assert f"{sentence} (p = {expert_a['permutation_p_holm']:.3f}" in note
    row_a = page.locator("#predictions-table tbody tr").filter(has=page.locator("th", has_text="A"))
    assert row_a.locator("td").nth(1).inner_text() == expert_a["statement"]
    drawn = page.evaluate(
        "() => document.getElementById('fig-predictions').data.flatMap((t) => t.customdata)"
    )
    assert {d[0] for d in drawn} == {"consensus"}
    screenshot(page, "trial-prediction-headline")


def test_an_unreliable_consensus_is_words_only_and_a_computing_evidence_says_so(page, demo_server):  # type: ignore[no-untyped-def]
    """A reference whose consensus does not hold (shown the server's own headline for the same
    answers with the consensus unreliable): no headline number, the sentence with its p; and
    while the evidence is computed, the page says so and headlines nothing."""
    open_as(page, demo_server, INSTRUCTOR, "/trials")
    trial = trial_ids(page, demo_server)["A1"]
    states = iter(["unreliable", "computing"])

    def answer(route) -> None:  # type: ignore[no-untyped-def]
        body = route.fetch().json()
        evidence = body["predictions"]
        if next(states) == "unreliable":
            evidence["targets"]["consensus"] |= {
                "reliable": False, "headline": False, "score": None, "low": None, "high": None,
                "permutation_p_holm": 0.23,
                "statement": not_reliable_sentence("consensus"),
            }  # fmt: skip
        else:
            evidence |= {"state": "computing", "targets": {}, "message": COMPUTING}
            body["figures"].pop("predictions")
        body["prediction_headline"] = prediction_headline(evidence)
        body["expert_answers_note"] = expert_answers_note(evidence)
        route.fulfill(json=body)

    page.route(f"**/api/v1/figures/trials/{trial['id']}", answer)
    page.goto(f"{demo_server.url}/trial?id={trial['id']}")
    wait_ready(page)
    shown = page.locator("#prediction-headline-sentence").inner_text()
    assert shown == "No predicted score is shown."
    detail = page.locator("#prediction-headline-detail").inner_text()
    assert detail.startswith(
        "Why: Force does not predict the experts' consensus scores better than their average "
        "yet (p = 0.230 after Holm's correction"
    )
    assert not re.search(r"\d\.\d of 3", page.locator("#prediction-headline").inner_text())
    page.goto(f"{demo_server.url}/trial?id={trial['id']}")
    wait_ready(page)
    assert page.locator("#prediction-headline-sentence").inner_text() == (
        "No predicted score is shown yet."
    )
    assert page.locator("#prediction-headline-detail").inner_text() == f"Why: {COMPUTING}."
    assert page.locator("#fig-predictions").text_content() == COMPUTING
