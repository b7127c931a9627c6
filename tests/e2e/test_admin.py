"""The admin page in a real browser: users, a token created and revoked, the audit log."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect
from tests.browser import release
from tests.e2e.conftest import screenshot

pytestmark = pytest.mark.e2e


def login(page, server, email: str, path: str) -> None:  # type: ignore[no-untyped-def]
    page.goto(server.url + path)
    page.wait_for_url("**/login**")
    page.get_by_label("Email").fill(email)
    page.get_by_label("Password").fill(server.passwords[email])
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url("**" + path)


def test_admin_creates_user_and_token_then_revokes_it(page, demo_server):
    page.on("dialog", lambda dialog: dialog.accept())
    login(page, demo_server, "admin@forceskill.local", "/admin")
    users = page.locator("#users-table tbody tr")
    expect(users).to_have_count(3)
    expect(page.locator("#audit-table tbody tr").first).to_be_visible()
    screenshot(page, "admin")

    page.get_by_role("button", name="New user").click()
    page.get_by_label("Email").fill("new.trainee@forceskill.local")
    page.get_by_label("Display name").fill("New Trainee")
    page.get_by_label("Role", exact=True).select_option("trainee")
    page.get_by_label("Initial password").fill("short")
    page.get_by_role("button", name="Create user").click()
    expect(page.locator("#user-form-error")).to_contain_text("at least 12 characters")
    page.get_by_role("button", name="Generate one").click()
    password = page.get_by_label("Initial password").input_value()
    assert len(password) == 16
    page.get_by_role("button", name="Create user").click()
    expect(users).to_have_count(4)
    expect(page.locator("#user-secret-value")).to_have_text(password)

    row = users.filter(has_text="new.trainee@forceskill.local")
    row.get_by_label("Role of New Trainee").select_option("instructor")
    expect(page.locator("#users-feedback")).to_have_text("New Trainee is now instructor.")
    row.get_by_role("button", name="Reset the password of New Trainee").click()
    expect(page.locator("#user-secret-label")).to_contain_text("New password for New Trainee")
    assert page.locator("#user-secret-value").inner_text() not in ("", password)
    row.get_by_role("button", name="Deactivate New Trainee").click()
    expect(row.locator(".badge-inactive")).to_have_text("deactivated")

    page.get_by_label("Token name").fill("lab bridge")
    page.get_by_label("ingest").check()
    page.get_by_role("button", name="Create token").click()
    secret = page.locator("#token-secret-value")
    expect(secret).to_have_text(re.compile(r"^fsk_"))
    token = secret.inner_text()
    tokens = page.locator("#tokens-table tbody tr")
    expect(tokens).to_have_count(1)
    assert token not in tokens.first.inner_text()
    expect(tokens.first).to_contain_text("read")
    expect(tokens.first).to_contain_text("ingest")
    screenshot(page, "admin-token-created")

    page.get_by_role("button", name="Revoke token lab bridge").click()
    expect(tokens.first.locator(".badge-revoked")).to_contain_text("revoked")
    expect(page.locator("#tokens-feedback")).to_have_text("Token “lab bridge” revoked.")
    response = page.request.get(
        demo_server.url + "/api/v1/instruments", headers={"Authorization": f"Bearer {token}"}
    )
    assert response.status == 401

    page.get_by_role("button", name="Refresh").click()
    page.get_by_label("Entity").select_option("api_token")
    audit = page.locator("#audit-table tbody tr")
    expect(audit).to_have_count(2)
    expect(audit.first).to_contain_text("revoke")
    screenshot(page, "admin-audit")


def test_an_older_audit_answer_arriving_late_does_not_replace_the_filtered_one(page, demo_server):
    login(page, demo_server, "admin@forceskill.local", "/admin")
    audit = page.locator("#audit-table tbody tr")
    expect(audit.first).to_be_visible()
    held = []  # the unfiltered reload, answered only after the filtered one

    def hold_unfiltered(route) -> None:  # type: ignore[no-untyped-def]
        if "entity=" in route.request.url:
            route.continue_()
        else:
            held.append(route)

    info = page.locator("#audit-page-info")
    unfiltered = info.inner_text()
    page.route("**/api/v1/audit?*", hold_unfiltered)
    page.get_by_role("button", name="Refresh").click()
    page.get_by_label("Entity").select_option("user")
    expect(info).not_to_have_text(unfiltered)  # the filtered answer is shown
    filtered = info.inner_text()
    assert held, "the unfiltered reload was not held"
    release(page, held[0])
    expect(page.locator("#audit-status")).to_have_text("")
    assert info.inner_text() == filtered
    assert all("user" in row for row in audit.all_inner_texts())


def test_instructor_is_turned_away(page, demo_server):
    login(page, demo_server, "instructor@forceskill.local", "/admin")
    expect(page.locator("#admin-denied")).to_contain_text("for administrators")
    assert page.locator("#admin-content").is_hidden()
    assert page.get_by_role("link", name="Admin").count() == 0


def test_admin_sets_the_retention_policy(page, demo_server):
    login(page, demo_server, "admin@forceskill.local", "/admin")
    expect(page.locator("#retention-source")).to_contain_text("No policy stored yet")
    page.get_by_label("Videos").fill("0")
    page.get_by_role("button", name="Save policy").click()
    expect(page.locator("#retention-error")).to_contain_text("whole days from 1 to 36500")
    page.get_by_label("Videos").fill("3650")
    page.get_by_label("Audit rows").fill("36500")
    page.get_by_role("button", name="Save policy").click()
    expect(page.locator("#retention-feedback")).to_contain_text("Policy saved")
    page.reload()
    expect(page.get_by_label("Videos")).to_have_value("3650")
    expect(page.get_by_label("Trials (with everything of them)")).to_have_value("")
    expect(page.locator("#retention-source")).to_contain_text("Stored")
