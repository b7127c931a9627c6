"""The subject page's legal hold and erasure in a real browser (admins): a hold placed keeps
the erase button disabled; lifted, the subject is erased once its code is typed exactly, once
however often the button is clicked. The
subject is made for the test, so the shared demo keeps its own."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect
from tests.e2e.test_admin import login

pytestmark = pytest.mark.e2e
CODE = "ERASE-ME-1"


def test_admin_holds_then_erases_a_subject(page, demo_server):
    login(page, demo_server, "admin@forceskill.local", "/admin")
    api = demo_server.url + "/api/v1"
    csrf = {"X-CSRF-Token": page.request.get(api + "/auth/status").json()["user"]["csrf_token"]}
    cohort = page.request.get(api + "/cohorts").json()[0]["id"]
    body = {"code": CODE, "cohort_id": cohort, "role": "student"}
    made = page.request.post(api + "/subjects", headers=csrf, data=body)
    assert made.status == 201, made.text()
    page.goto(demo_server.url + f"/subject?id={made.json()['id']}")
    expect(page.locator("#hold-state")).to_contain_text("No legal hold")
    page.get_by_label("Reason for the hold").fill("inquiry 7")
    page.get_by_role("button", name="Place hold").click()
    expect(page.locator("#hold-state")).to_contain_text("inquiry 7")
    expect(page.get_by_role("button", name="Erase subject")).to_be_disabled()
    page.get_by_role("button", name="Lift hold").click()
    expect(page.locator("#hold-state")).to_contain_text("No legal hold")
    page.get_by_label("Type the subject's code to confirm").fill(CODE + "x")
    page.get_by_role("button", name="Erase subject").click()
    expect(page.locator("#governance-feedback")).to_contain_text(f"Type {CODE} exactly")
    page.get_by_label("Type the subject's code to confirm").fill(CODE)
    # a double click erases once: before the button was off in flight, the second POST got a
    # 404 (a console error, which fails the test) after the first had erased the subject
    erasures: list[str] = []
    page.on("request", lambda r: erasures.append(r.url) if r.url.endswith("/erase") else None)
    page.get_by_role("button", name="Erase subject").dblclick()
    expect(page.locator("#report-title")).to_have_text("Subject erased")
    assert page.request.get(api + f"/subjects/{made.json()['id']}").status == 404
    assert len(erasures) == 1, erasures
