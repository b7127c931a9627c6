"""The page shell in a real browser: log in with the demo's printed passwords, see the trials."""

from __future__ import annotations

import pytest
from tests.e2e.conftest import screenshot

pytestmark = pytest.mark.e2e


def login(page, server, email: str) -> None:  # type: ignore[no-untyped-def]
    page.goto(server.url + "/trials")
    page.wait_for_url("**/login**")
    page.get_by_label("Email").fill(email)
    page.get_by_label("Password").fill(server.passwords[email])
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url("**/trials")


def test_demo_prints_three_accounts(demo_server):
    assert set(demo_server.passwords) == {
        "admin@forceskill.local",
        "instructor@forceskill.local",
        "trainee@forceskill.local",
    }


def test_instructor_sees_all_reference_trials(page, demo_server):
    page.goto(demo_server.url + "/login")
    screenshot(page, "login")
    login(page, demo_server, "instructor@forceskill.local")
    page.wait_for_selector("#trials-table tbody tr")
    page.select_option("#filter-cohort", label="Reference cohort (Straizys 2022)")
    page.wait_for_function("document.querySelector('#page-info').textContent.includes('18 trials')")
    screenshot(page, "trials-instructor")


def test_trainee_sees_only_own_trials(page, demo_server):
    """The demo trainee starts with no trials; other tests may have recorded some for them."""
    login(page, demo_server, "trainee@forceskill.local")
    page.wait_for_function(
        "document.querySelector('#trials-status').hidden"
        " || document.querySelector('#trials-status').textContent.includes('No trials')"
    )
    subjects = page.locator("#trials-table tbody tr td:nth-child(2)").all_inner_texts()
    assert set(subjects) <= {"DEMO-01"}
    screenshot(page, "trials-trainee")


def test_wrong_password_shows_error(page, demo_server):
    page.expected_errors.append("status of 401")
    page.goto(demo_server.url + "/login")
    page.get_by_label("Email").fill("trainee@forceskill.local")
    page.get_by_label("Password").fill("not the password")
    page.get_by_role("button", name="Log in").click()
    error = page.locator("#login-error")
    error.wait_for(state="visible")
    assert "wrong email or password" in error.inner_text()
