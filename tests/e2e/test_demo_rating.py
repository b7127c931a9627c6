"""The demo instructor rates in a real browser on a fresh demo (issue 22, row 6): no admin step,
the page names the instructor's own 0-5 scale first and the unrounded 0-3 value the analyses
read, and the rating is stored with its raw score and scale as given. A demo of its own: the
shared one's cohort figures count each expert's ratings of the reference cohort."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from playwright.sync_api import expect
from tests.e2e.conftest import DemoServer, demo_env, screenshot, serving_own_demo
from tests.e2e.test_rating import INSTRUCTOR, api_client, open_as, wait_ready

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def fresh_demo(tmp_path_factory: pytest.TempPathFactory, demo_server) -> Iterator[DemoServer]:
    with serving_own_demo(
        demo_server, tmp_path_factory.mktemp("rating-demo"), demo_env()
    ) as server:
        yield server


def test_the_demo_instructor_rates_on_their_scale_and_sees_the_0_to_3_value(page, fresh_demo):
    api = api_client(fresh_demo, INSTRUCTOR)
    trials = api.get("/trials", params={"page_size": 200}).json()["items"]
    trial = next(t for t in trials if t["label"] == "T")  # the unlabelled trial nobody rated

    open_as(page, fresh_demo, INSTRUCTOR, f"/trial?id={trial['id']}")
    wait_ready(page)
    expect(page.locator("#my-rating-form")).to_be_visible(timeout=60_000)
    expect(page.locator("#my-rating-hint")).to_be_hidden()
    expect(page.locator("#my-rating-as")).to_have_text(
        "You rate as Demo instructor (expert DEMO), whole points 0-5; the analyses read it in "
        "proportion on 0-3, unrounded."
    )
    page.get_by_label("Your score").select_option("4")
    page.get_by_label("Your comment").fill("Steady, a little slow on the second cut.")
    page.get_by_role("button", name="Save rating").click()
    expect(page.locator("#my-rating-saved")).to_have_text(
        "Saved: expert DEMO scores this trial 4 / 5 — 2.4 on the 0-3 scale the analyses read."
    )
    listed = page.locator("#ratings li").filter(has_text="Demo instructor")
    expect(listed.locator(".score")).to_have_text("4 / 5 — 2.4 on the 0-3 scale the analyses read")
    screenshot(page, "rating-demo-instructor")

    (stored,) = api.get("/ratings", params={"trial_id": trial["id"]}).json()
    assert (stored["raw_score"], stored["raw_scale_max"]) == (4, 5)
    assert (stored["score"], stored["scale_min"], stored["scale_max"]) == (2.4, 0, 3)
    assert stored["comment"] == "Steady, a little slow on the second cut."

    # the shipped cohort's expert B as Table A.1 prints it: raw 3 of 5 stored as the thesis' 2
    e = next(t for t in trials if t["label"] == "E")
    page.goto(f"{fresh_demo.url}/trial?id={e['id']}")
    wait_ready(page)
    b = page.locator("#ratings li").filter(has_text="Expert B").locator(".score")
    expect(b).to_have_text(
        "3 / 5 — 2 on the 0-3 scale the analyses read, as entered (in proportion 1.8)"
    )
    api.close()
