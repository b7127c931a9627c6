"""The instruments page in a real browser: an instructor runs a simulated load test."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect
from tests.browser import StaleAnswer
from tests.e2e.conftest import screenshot
from tests.e2e.live_support import api

pytestmark = pytest.mark.e2e

AXIS_TITLES = "text.xtitle, text.x2title, text.ytitle, text.y2title"
READINGS_DRAWN = "(document.getElementById('calibration-plot').data?.[0]?.x?.length ?? 0)"
"""How many readings the plot's first trace (the load test's readings) was drawn with."""
FITS_820 = """document.documentElement.scrollWidth <= 820
  && document.querySelector('#calibration-plot .main-svg').getBoundingClientRect().right <= 820"""


def login(page, server, email: str, path: str) -> None:  # type: ignore[no-untyped-def]
    page.goto(server.url + path)
    page.wait_for_url("**/login**")
    page.get_by_label("Email").fill(email)
    page.get_by_label("Password").fill(server.passwords[email])
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url("**" + path)


def loaded(page) -> None:  # type: ignore[no-untyped-def]
    """Wait until the instrument list has been fetched (whatever it holds)."""
    expect(page.locator("#instruments-status")).not_to_have_class(re.compile("loading"))


def test_instructor_runs_simulated_load_test(page, demo_server):
    login(page, demo_server, "instructor@forceskill.local", "/instruments")
    page.get_by_role("link", name="Instruments").wait_for()
    loaded(page)
    screenshot(page, "instruments")

    page.get_by_role("button", name="New instrument").click()
    page.get_by_label("Serial number").fill("E2E-LT-1")
    page.get_by_label("Name").fill("Load-test scalpel")
    page.get_by_role("button", name="Create instrument").click()
    card = page.locator("article", has_text="E2E-LT-1")
    card.get_by_text("No calibration yet").wait_for()

    card.get_by_role("button", name="Run load test").click()
    page.get_by_label("Readings per step").fill("5")
    page.get_by_role("button", name="Start load test").click()
    expect(page.locator("#step-counter")).to_have_text("Step 1 of 19")
    expect(page.locator("#step-instruction")).to_have_text("Put 100 g on the blade")

    # Step 1 typed by the operator with a wrong count first: the page says what is wrong.
    page.get_by_label(re.compile("^Readings \\(counts\\)")).fill("10 20 abc")
    page.get_by_role("button", name="Record step").click()
    expect(page.locator("#step-error")).to_contain_text("“abc” is not a number")

    # Step 1 simulated, then the rest at once.
    page.get_by_role("button", name="Simulate readings", exact=True).click()
    expect(page.locator("#step-readings-count")).to_have_text("5 of 5 readings")
    expect(page.locator("#simulated-banner")).to_be_visible()
    page.get_by_role("button", name="Record step").click()
    expect(page.locator("#step-instruction")).to_have_text("Add 100 g")
    screenshot(page, "instruments-load-test-step")
    page.get_by_role("button", name="Simulate all remaining steps").click()
    page.get_by_text("All 19 steps recorded").wait_for()
    expect(page.locator("#steps-table tbody tr")).to_have_count(19)

    page.get_by_role("button", name="Fit calibration").click()
    page.locator("#result-metrics").get_by_text("counts/N").wait_for()
    sensitivity = float(page.locator("#result-metrics .value").first.inner_text().replace(",", ""))
    assert sensitivity == pytest.approx(3752, rel=0.02)
    expect(page.locator("#fit-status")).to_contain_text("simulated")

    page.wait_for_selector("#calibration-plot .main-svg")
    axes = page.locator("#calibration-plot").locator(AXIS_TITLES).all_text_contents()
    assert set(axes) == {"Load (N)", "Reading (counts)", "Residual (counts)"}
    points = page.locator("#calibration-plot .scatterlayer .trace").first.locator(".point")
    assert points.count() == 19 * 5
    rows = card.locator("tbody tr")
    expect(rows).to_have_count(1)
    assert "Simulated" in rows.first.inner_text()
    assert "in use" in rows.first.inner_text()
    screenshot(page, "instruments-load-test-fitted")

    page.get_by_role("button", name="Close").last.click()
    expect(page.locator("#plot-panel")).to_be_hidden()
    rows.first.get_by_role("button", name=re.compile("^Plot the load test")).click()
    expect(page.locator("#plot-status")).to_be_hidden()
    expect(page.locator("#calibration-plot")).to_be_visible()
    points = page.locator("#calibration-plot .scatterlayer .trace").first.locator(".point")
    expect(points).to_have_count(19 * 5)

    page.set_viewport_size({"width": 820, "height": 1180})
    page.wait_for_function(FITS_820)
    screenshot(page, "instruments-tablet")


def test_trainee_sees_instruments_without_actions(page, demo_server):
    login(page, demo_server, "trainee@forceskill.local", "/instruments")
    loaded(page)
    assert page.get_by_role("button", name="New instrument").is_hidden()
    assert page.get_by_role("button", name="Run load test").count() == 0
    assert page.get_by_role("link", name="Instruments").count() == 0


def test_a_stored_plot_answered_late_does_not_replace_the_one_opened_since(page, demo_server):
    """The older plot's answer is held (as the server gave it) until the newer one is drawn."""
    login(page, demo_server, "instructor@forceskill.local", "/instruments")
    loaded(page)
    created = api(page, "POST", "/instruments", {"serial": "E2E-STALE-1", "name": "Two tests"})
    assert created.status == 201, created.text()
    for readings in (3, 5):  # two stored load tests, told apart by their number of points
        simulated = api(
            page, "GET", f"/instruments/load-test/simulated?readings_per_step={readings}"
        ).json()
        body = {"masses_kg": simulated["masses_kg"], "readings_per_step": readings,
                "steps": simulated["readings"], "source": "simulated"}  # fmt: skip
        stored = api(page, "POST", f"/instruments/{created.json()['id']}/load-tests", body)
        assert stored.status == 201, stored.text()
    page.reload()
    loaded(page)
    rows = page.locator("article", has_text="E2E-STALE-1").locator("tbody tr")
    expect(rows).to_have_count(2)  # newest first: 5 readings per step, then 3
    older = StaleAnswer(page, "**/api/v1/instruments/*/calibrations/*/load-test")
    plot = re.compile("^Plot the load test")
    rows.nth(1).get_by_role("button", name=plot).click()  # 3 readings per step: held
    older.wait_held()
    rows.nth(0).get_by_role("button", name=plot).click()  # 5 readings per step: drawn
    page.wait_for_function(f"() => {READINGS_DRAWN} === 19 * 5")
    older.deliver()
    assert page.evaluate(f"() => {READINGS_DRAWN}") == 19 * 5
