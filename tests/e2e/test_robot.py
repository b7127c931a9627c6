"""The Robot lab in a real browser: DMP rollouts of the numerical example, a simulated rho study
watched iteration by iteration, the medium experiment; trainees are kept out."""

from __future__ import annotations

import re

import pytest
from tests.e2e.conftest import screenshot
from tests.e2e.test_shell import login

pytestmark = pytest.mark.e2e

INSTRUCTOR = "instructor@forceskill.local"


def open_lab(page, server, email: str = INSTRUCTOR) -> None:  # type: ignore[no-untyped-def]
    login(page, server, email)
    page.get_by_role("link", name="Robot lab").click()
    page.wait_for_url("**/robot")
    page.locator("#dmp-section").wait_for(state="visible")


def test_numerical_example_rollouts(page, demo_server):
    open_lab(page, demo_server)
    page.get_by_role("button", name="Add numerical example").click()
    page.wait_for_function("document.querySelector('#dmp-status').textContent.includes('Added')")
    page.get_by_label("Duration τ (s)").fill("")
    page.get_by_role("button", name="Roll out").click()
    page.locator("#dmp-table tbody tr[data-kind='optimised']").wait_for(timeout=60_000)
    cells = page.locator("#dmp-table tbody tr[data-kind='optimised'] td")
    assert float(cells.nth(0).inner_text()) <= 2.0  # position RMSE in mm
    assert float(cells.nth(1).inner_text()) <= 1e-9  # max |c^T p_dot| in m/s
    regular = page.locator("#dmp-table tbody tr[data-kind='regular'] td").nth(1).inner_text()
    assert float(regular) > 0.1
    for figure in ("#dmp-path", "#dmp-traces", "#dmp-residual"):
        page.locator(f"{figure}[data-rendered='true']").wait_for()
    screenshot(page, "robot-dmp")


def test_simulated_study_is_watched_and_labelled(page, demo_server):
    open_lab(page, demo_server)
    page.get_by_label("Objective").select_option("feature:smoothness")
    page.get_by_label("Iterations").fill("4")
    page.get_by_role("button", name="Create and run simulated study").click()
    page.wait_for_function(
        "document.querySelector('#study-status').textContent.startsWith('Done')", timeout=180_000
    )
    assert "SIMULATED" in page.locator("#study-banner").inner_text()
    reference = page.request.get(demo_server.url + "/api/v1/reference").json()
    assert f"“{reference['name']}”" in page.locator("#study-reference").inner_text()
    assert page.locator("#study-table tbody tr").count() == 4
    page.locator("#study-gp[data-rendered='true']").wait_for()
    slider = page.get_by_label("Iteration shown")
    slider.focus()
    page.keyboard.press("Home")
    page.wait_for_function(
        "document.querySelector('#study-iteration-value').textContent.startsWith('1 of 4')"
    )
    assert page.locator("#studies-table tbody tr").count() >= 1
    screenshot(page, "robot-study")


def test_medium_experiment_shows_both_rates(page, demo_server):
    open_lab(page, demo_server)
    page.get_by_label("Random boundaries").fill("40")
    page.get_by_role("button", name="Run simulated experiment").click()
    page.locator("#medium-figure[data-rendered='true']").wait_for(timeout=120_000)
    summary = page.locator("#medium-summary").inner_text()
    assert "SIMULATED" in summary and "Open loop" in summary and "closed loop" in summary
    screenshot(page, "robot-medium")


def test_trainee_is_told_the_lab_is_not_for_them(page, demo_server):
    login(page, demo_server, "trainee@forceskill.local")
    assert page.get_by_role("link", name="Robot lab").count() == 0
    page.goto(demo_server.url + "/robot")
    page.wait_for_function(
        "document.querySelector('#lab-status').textContent.includes('instructors and admins')"
    )
    assert page.locator("#dmp-section").is_hidden()


def test_phantom_report_beside_the_thesis_values(page, demo_server):
    open_lab(page, demo_server)
    page.get_by_role("button", name="Compare the phantom with the thesis").click()
    page.locator("#phantom-view").wait_for(state="visible", timeout=600_000)
    assert "SIMULATED" in page.locator("#phantom-banner").inner_text()
    rows = page.locator("#phantom-features tbody tr")
    assert rows.count() == 5
    consistency = page.locator("#phantom-features tbody tr[data-feature='consistency'] td")
    assert consistency.nth(0).inner_text() == "0.82"  # the thesis' r beside the simulated ones
    heads = page.locator("#phantom-features thead th.interval-head")
    assert heads.all_text_contents() == ["90 % interval of r"] * 2  # shown in capitals by CSS
    for mode in ("thesis", "forceskill"):
        smoothness = page.locator("#phantom-features tr[data-feature='smoothness']")
        assert float(smoothness.locator(f"td[data-mode='{mode}']").inner_text()) > 0
        interval = smoothness.locator(f"td[data-interval='{mode}']").inner_text()
        assert re.fullmatch(r"-?\d\.\d\d to -?\d\.\d\d", interval), interval
    failed = page.locator("#phantom-failed").inner_text()
    assert failed == (
        "Every checked chapter 6 finding is matched (the phantom is calibrated to them)."
    ) or (failed.startswith("Not matched: ") and "% of seed resamples" in failed)
    amplitude = page.locator("#phantom-features tbody tr[data-feature='amplitude'] td").nth(0)
    assert amplitude.inner_text() == "not significant"
    assert page.locator("#phantom-experts tbody tr").count() == 4
    assert "near 6" in page.locator("#phantom-experts tr[data-expert='A']").inner_text()
    screenshot(page, "robot-phantom-report")
