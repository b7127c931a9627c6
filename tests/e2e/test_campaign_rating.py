"""A rating campaign in a real browser (issue 26): the instructor makes one on the campaigns
page over the 18 reference trials with three rater accounts, each rater scores every trial on
the rater's page with the keyboard only (a digit, then "n"), and the instructor's page shows the
reliability update as the ratings land.

The test runs its own demo server: the rater accounts it adds would change what the shared
demo's admin page lists.
"""

from __future__ import annotations

import re
from collections.abc import Iterator

import httpx
import pytest
from playwright.sync_api import expect
from tests.browser import csp_safe_wait_for_function
from tests.e2e.conftest import DemoServer, demo_env, screenshot, serving_own_demo

pytestmark = pytest.mark.e2e

ADMIN = "admin@forceskill.local"
INSTRUCTOR = "instructor@forceskill.local"
RATERS = [(f"rater{i}@forceskill.local", f"Rater {i}") for i in range(1, 4)]
RATER_PASSWORD = "campaign rater passphrase"
N_TRIALS = 18


@pytest.fixture(scope="module")
def own_demo(tmp_path_factory: pytest.TempPathFactory, demo_server) -> Iterator[DemoServer]:
    with serving_own_demo(
        demo_server, tmp_path_factory.mktemp("campaign-demo"), demo_env()
    ) as server:
        admin = httpx.Client(base_url=server.url + "/api/v1", timeout=120)
        login = admin.post(
            "/auth/login", json={"email": ADMIN, "password": server.passwords[ADMIN]}
        )
        admin.headers["X-CSRF-Token"] = login.json()["csrf_token"]
        for email, name in RATERS:
            made = admin.post(
                "/users",
                json={"email": email, "display_name": name, "role": "rater",
                      "password": RATER_PASSWORD},
            )  # fmt: skip
            assert made.status_code == 201, made.text
            server.passwords[email] = RATER_PASSWORD
        admin.close()
        yield server


def log_in(page, server: DemoServer, email: str, path: str) -> None:  # type: ignore[no-untyped-def]
    page.goto(server.url + path)
    page.wait_for_url("**/login**")
    page.get_by_label("Email").fill(email)
    page.get_by_label("Password").fill(server.passwords[email])
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url(f"**{path}")


def new_page(browser):  # type: ignore[no-untyped-def]
    """A page of its own context, recording console errors (checked at the end)."""
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    page = context.new_page()
    csp_safe_wait_for_function(page)
    page.console_errors = []
    page.on("console", lambda m: page.console_errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: page.console_errors.append(str(e)))
    return page


def score_for(alias: str, rater: int) -> int:
    """A 0-3 score the raters mostly share per trial (from its alias), the third one higher."""
    base = sum(map(ord, alias)) % 4
    return min(3, base + 1) if rater == 2 and base % 2 else base


def n_final(page) -> int:  # type: ignore[no-untyped-def]
    return int(page.locator("#reliability-when").get_attribute("data-n-final") or -1)


def test_three_raters_rate_by_keyboard_and_the_instructor_sees_reliability_update(
    page, browser, own_demo
):
    log_in(page, own_demo, INSTRUCTOR, "/campaigns")
    page.get_by_label("Name", exact=True).fill("Reference cohort, blinded")
    page.get_by_label("Form", exact=True).select_option("thesis")
    page.get_by_label("Trials of cohort").select_option(label="Reference cohort (Straizys 2022)")
    expect(page.locator("#new-trials legend")).to_have_text(f"Trials ({N_TRIALS})")
    for _, name in RATERS:
        page.get_by_label(f"{name} (rater)").check()
    page.get_by_label("Ratings per trial").fill("3")
    page.get_by_role("button", name="Create campaign").click()
    page.wait_for_url(re.compile(r".*/campaigns\?id=\d+$"))
    campaign_id = int(page.url.rsplit("=", 1)[1])
    # the first heavy read may wait for its worker process to start (docs/architecture.md)
    expect(page.locator("#reliability-when")).to_have_attribute(
        "data-n-final", "0", timeout=120_000
    )
    total = page.locator("#reliability-table tbody tr[data-key=total] td")
    expect(total.nth(2)).to_have_text("—")

    raters = []
    for index, (email, _) in enumerate(RATERS):
        rater = new_page(browser)
        log_in(rater, own_demo, email, f"/rate?campaign={campaign_id}")
        expect(rater.locator("#rate-progress")).to_have_text(f"0 of {N_TRIALS} rated")
        aliases = []
        for done in range(N_TRIALS):
            alias = rater.locator("#rate-alias")
            expect(rater.locator("#force-figure")).to_have_attribute("data-rendered", "true")
            name = alias.inner_text()
            aliases.append(name)
            rater.keyboard.press(str(score_for(name, index)))
            expect(rater.locator(".point[aria-pressed=true]")).to_have_count(1)
            if index == 0 and done == 0:
                screenshot(rater, "campaign-rater-item")
            rater.keyboard.press("n")
            expect(rater.locator("#rate-progress")).to_have_text(f"{done + 1} of {N_TRIALS} rated")
        expect(rater.locator("#rate-done")).to_contain_text(f"All done: {N_TRIALS} of {N_TRIALS}")
        assert len(set(aliases)) == N_TRIALS
        if index == 0:  # amend the first trial: Enter on its button, a digit, the reason, Esc, n
            amend = rater.get_by_role("button", name=f"Amend {aliases[0]}")
            amend.focus()
            rater.keyboard.press("Enter")
            expect(rater.locator("#rate-alias")).to_have_text(aliases[0])
            expect(rater.locator("#rate-reason-row")).to_be_visible()
            rater.keyboard.press(str(3 - score_for(aliases[0], index)))
            rater.locator("#rate-reason").focus()
            rater.keyboard.type("re-watched the force profile")
            rater.keyboard.press("Escape")
            rater.keyboard.press("n")
            expect(rater.locator("#rate-done")).to_be_visible()
            expect(rater.get_by_text("revision 2")).to_have_count(1)
        raters.append(aliases)
        # the instructor's page follows the ratings as they land
        page.wait_for_function(
            f"document.querySelector('#reliability-when').dataset.nFinal === "
            f"'{N_TRIALS * (index + 1)}'",
            timeout=60_000,
        )
        if index == 0:
            screenshot(rater, "campaign-rater-done")
        assert rater.console_errors == []
        rater.context.close()
    assert raters[0] != raters[1]  # each rater's own order
    expect(total.nth(2)).not_to_have_text("—")
    expect(total.nth(1)).to_contain_text("ICC(2,1)")
    assert n_final(page) == 3 * N_TRIALS
    expect(page.locator("#bias-table tbody tr")).to_have_count(3)
    expect(page.locator("#model-line")).to_contain_text("MAE")
    screenshot(page, "campaign-reliability")
    # closing asks first (it ends the ratings and judges the trials waiting for the consensus)
    page.get_by_role("button", name="Close campaign").click()
    expect(page.locator("#close-confirm")).to_be_visible()
    expect(page.locator("#close-confirm-text")).to_contain_text("judged now")
    page.get_by_role("button", name="Keep it open").click()
    expect(page.locator("#close-confirm")).to_be_hidden()
    expect(page.locator("#detail-meta")).to_contain_text(" · open · ")
    page.get_by_role("button", name="Close campaign").click()
    page.get_by_role("button", name="Yes, close it").click()
    expect(page.locator("#detail-meta")).to_contain_text(" · closed · ")
    expect(page.locator("#detail-close")).to_be_hidden()
    expect(page.locator("#close-confirm")).to_be_hidden()
