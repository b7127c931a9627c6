"""Ratings in the dashboard in a real browser (issue 12 item 6): an admin links the demo
instructor (unlinked from the demo's own expert first) to expert A on the admin page; the
instructor rates trial G on its report page and the cohort page's ICC(2,1) changes to the value
the API computes. The demo server is shared, so the test puts the ratings and links back as it
found them."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest
from playwright.sync_api import expect
from tests.browser import csp_safe_wait_for_function
from tests.e2e.conftest import DemoServer, screenshot

pytestmark = pytest.mark.e2e

ADMIN = "admin@forceskill.local"
INSTRUCTOR = "instructor@forceskill.local"
ICC2_ROW = "two-way random, absolute, single"
READY = "document.querySelector('#report-status').hidden"
FAILED = "document.querySelector('#report-status').classList.contains('error')"


def open_as(page, server: DemoServer, email: str, path: str) -> None:  # type: ignore[no-untyped-def]
    """Log in through the page asked for (it redirects to the login page and back)."""
    page.goto(server.url + path)
    page.wait_for_url("**/login**")
    page.get_by_label("Email").fill(email)
    page.get_by_label("Password").fill(server.passwords[email])
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url(f"**{path}")


def wait_ready(page) -> None:  # type: ignore[no-untyped-def]
    page.wait_for_function(f"{READY} || {FAILED}", timeout=120_000)
    assert not page.evaluate(FAILED), page.locator("#report-status").inner_text()


def api_client(server: DemoServer, email: str) -> httpx.Client:
    http = httpx.Client(base_url=server.url + "/api/v1", timeout=300)
    response = http.post("/auth/login", json={"email": email, "password": server.passwords[email]})
    assert response.status_code == 200, response.text
    http.headers["X-CSRF-Token"] = response.json()["csrf_token"]
    return http


def shown_icc2(page) -> str:  # type: ignore[no-untyped-def]
    row = page.locator("#icc-table tbody tr").filter(has_text=ICC2_ROW)
    return row.locator("td").first.inner_text()


@pytest.fixture
def instructor_page(browser) -> Iterator[object]:  # type: ignore[no-untyped-def]
    """A second browser context for the instructor, failing on console errors like `page`."""
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    page = context.new_page()
    csp_safe_wait_for_function(page)
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    yield page
    context.close()
    assert errors == [], f"console errors: {errors}"


@pytest.fixture
def trial_g(demo_server: DemoServer) -> Iterator[dict]:  # type: ignore[type-arg]
    """Trial G and expert A as the shipped cohort has them, the demo instructor unlinked from
    the demo's own expert; restored after (rating, A unlinked, the demo expert linked)."""
    admin = api_client(demo_server, ADMIN)
    trials = admin.get("/trials", params={"page_size": 200}).json()["items"]
    trial = next(t for t in trials if t["label"] == "G")
    experts = {e["code"]: e for e in admin.get("/experts").json()}
    expert, own = experts["A"], experts["DEMO"]
    (link,) = [k for k in admin.get("/expert-links").json() if k["expert_id"] == own["id"]]
    assert admin.delete(f"/experts/{own['id']}/link").status_code == 204
    (rating,) = [r for r in admin.get("/ratings", params={"trial_id": trial["id"]}).json()
                 if r["expert_id"] == expert["id"]]  # fmt: skip
    yield {"trial": trial, "expert": expert, "rating": rating}
    restored = admin.patch(
        f"/ratings/{rating['id']}", json={"score": rating["score"], "comment": rating["comment"]}
    )
    assert restored.status_code == 200, restored.text
    if any(k["expert_id"] == expert["id"] for k in admin.get("/expert-links").json()):
        assert admin.delete(f"/experts/{expert['id']}/link").status_code == 204
    relinked = admin.put(f"/experts/{own['id']}/link", json={"user_id": link["user_id"]})
    assert relinked.status_code == 200, relinked.text
    admin.close()


def test_an_instructor_rates_a_trial_and_sees_icc_change(
    page, instructor_page, demo_server, trial_g
):
    expert, trial = trial_g["expert"], trial_g["trial"]
    assert trial_g["rating"]["score"] == 3  # Table A.1: expert A gave G a 3

    # the admin links the demo instructor to expert A
    open_as(page, demo_server, ADMIN, "/admin")
    row = page.locator("#experts-table tbody tr").filter(has_text="Expert A")
    row.get_by_label("Account that rates as expert A").select_option(
        label=f"Demo instructor ({INSTRUCTOR})"
    )
    row.get_by_role("button", name="Save who rates as expert A").click()
    expect(page.locator("#experts-feedback")).to_have_text("Demo instructor now rates as expert A.")
    screenshot(page, "rating-admin-link")

    # the instructor reads the agreement first
    instructor = instructor_page
    cohort_url = "/cohort"
    open_as(instructor, demo_server, INSTRUCTOR, cohort_url)
    wait_ready(instructor)
    before = shown_icc2(instructor)
    assert before == "0.44"  # ICC(2,1) of Table A.1 is 0.437 (docs/reproduction.md)

    # rates trial G on its report page as expert A
    instructor.goto(f"{demo_server.url}/trial?id={trial['id']}")
    wait_ready(instructor)
    form = instructor.locator("#my-rating-form")
    expect(form).to_be_visible(timeout=60_000)
    expect(instructor.locator("#my-rating-as")).to_contain_text("expert A")
    expect(instructor.get_by_label("Your score")).to_have_value("3")
    instructor.get_by_label("Your score").select_option("0")
    instructor.get_by_label("Your comment").fill("Dragging the blade; no skin traction.")
    instructor.get_by_role("button", name="Save rating").click()
    expect(instructor.locator("#my-rating-saved")).to_have_text(
        "Saved: expert A scores this trial 0 / 3."
    )
    listed = instructor.locator("#ratings li").filter(has_text=expert["name"])
    expect(listed).to_contain_text("0 / 3")
    expect(listed).to_contain_text("Dragging the blade")
    screenshot(instructor, "rating-trial-report")

    # and sees the agreement change on the cohort page, to the API's value
    instructor.goto(demo_server.url + cohort_url)
    wait_ready(instructor)
    after = shown_icc2(instructor)
    cohort_id = instructor.locator("#filter-cohort").input_value()
    body = instructor.request.get(  # a heavy read: as long as the page may take (wait_ready)
        f"{demo_server.url}/api/v1/figures/cohort?cohort_id={cohort_id}", timeout=120_000
    )
    body = body.json()
    (icc2,) = [f["icc"] for f in body["agreement"]["icc"] if f["form"] == "ICC2"]
    assert after == f"{icc2:.2f}"
    assert after != before
    instructor.locator("#icc-table").scroll_into_view_if_needed()
    screenshot(instructor, "rating-cohort-icc")

    # the thesis' exclusion of G and I for experts A and C is an option on the same page
    instructor.get_by_label("Leave out G and I for experts A and C (thesis Fig. 5.13)").check()
    expect(instructor.locator("#agreement-hint")).to_contain_text(
        "leaving out A on G", timeout=60_000
    )
    expect(instructor.locator("#agreement-hint")).to_contain_text("13 trials")

    # the admin unlinks the instructor on the admin page: rating stops, the rating stays
    row.get_by_label("Account that rates as expert A").select_option(label="nobody")
    row.get_by_role("button", name="Save who rates as expert A").click()
    expect(page.locator("#experts-feedback")).to_have_text(
        "Nobody rates as expert A now; its ratings stay."
    )
    instructor.goto(f"{demo_server.url}/trial?id={trial['id']}")
    wait_ready(instructor)
    expect(instructor.locator("#my-rating-hint")).to_contain_text("ask an admin to link")
    expect(instructor.locator("#my-rating-form")).to_be_hidden()
    expect(instructor.locator("#ratings li").filter(has_text=expert["name"])).to_contain_text(
        "0 / 3"
    )
