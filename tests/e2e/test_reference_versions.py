"""An admin builds a site reference version on the admin page (with its progress), activates it,
re-analyses the old trials as a batch, and a new fit's trial and subject reports name the version
(issue 12 item 7).

The test runs its own demo server: activating a version would change what every other e2e test
of the shared demo sees.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator

import pytest
from playwright.sync_api import expect
from tests.browser import StaleAnswer
from tests.e2e.conftest import DemoServer, demo_env, screenshot, serving_own_demo

pytestmark = pytest.mark.e2e

ADMIN = "admin@forceskill.local"
NAME = "Site reference e2e"
JOB_DEADLINE_S = 300
RECORD_MESSAGES = """() => {
  window.jobMessages = [];
  const target = document.getElementById("reference-job");
  new MutationObserver(() => window.jobMessages.push(target.textContent))
    .observe(target, { childList: true, characterData: true, subtree: true });
}"""


@pytest.fixture(scope="module")
def own_demo(tmp_path_factory: pytest.TempPathFactory, demo_server) -> Iterator[DemoServer]:
    with serving_own_demo(
        demo_server, tmp_path_factory.mktemp("reference-demo"), demo_env()
    ) as server:
        yield server


def login(page, server: DemoServer, path: str) -> None:  # type: ignore[no-untyped-def]
    page.goto(server.url + path)
    page.wait_for_url("**/login**")
    page.get_by_label("Email").fill(ADMIN)
    page.get_by_label("Password").fill(server.passwords[ADMIN])
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url("**" + path)


def fit_now(page, server: DemoServer, trial_id: int) -> None:  # type: ignore[no-untyped-def]
    """POST the trial's fit as the logged-in admin; follow its job when it answers 202."""
    csrf = page.request.get(server.url + "/api/v1/auth/status").json()["user"]["csrf_token"]
    response = page.request.post(
        f"{server.url}/api/v1/trials/{trial_id}/fit", headers={"X-CSRF-Token": csrf}
    )
    assert response.status in (201, 202), response.text()
    if response.status == 202:
        job_url = server.url + response.headers["location"]
        deadline = time.monotonic() + JOB_DEADLINE_S
        while (job := page.request.get(job_url).json())["state"] not in ("succeeded", "failed"):
            assert time.monotonic() < deadline, job
            page.wait_for_timeout(200)
        assert job["state"] == "succeeded", job


def an_older_list_answered_late_is_dropped(page, server: DemoServer) -> None:  # type: ignore[no-untyped-def]
    """Activating the new version reloads the list; that answer (the new version active) is
    held while the shipped one is activated again and a rebuild (the same job, answered at once)
    reloads the list, then given: the page keeps the newer list (the shipped version active)."""
    versions = page.locator("#references-table tbody tr")
    shipped = versions.filter(has_text="Shipped reference")
    older = StaleAnswer(page, server.url + "/api/v1/references")
    versions.filter(has_text=NAME).get_by_role("button", name=f"Activate {NAME}").click()
    expect(page.locator("#references-feedback")).to_contain_text(f"“{NAME}” is active")
    older.wait_held()
    rows = page.request.get(server.url + "/api/v1/references").json()
    shipped_id = next(r["id"] for r in rows if r["name"].startswith("Shipped reference"))
    csrf = page.request.get(server.url + "/api/v1/auth/status").json()["user"]["csrf_token"]
    again = page.request.post(
        f"{server.url}/api/v1/references/{shipped_id}/activate", headers={"X-CSRF-Token": csrf}
    )
    assert again.ok, again.text()
    page.get_by_role("button", name="Build version").click()  # the same job again, then reloads
    site_button = versions.filter(has_text=NAME).get_by_role("button", name=f"Activate {NAME}")
    expect(site_button).to_be_enabled(timeout=JOB_DEADLINE_S * 1000)  # drawn anew, not waiting
    expect(shipped.locator(".badge-active")).to_have_text("active")
    older.deliver()
    assert shipped.locator(".badge-active").count() == 1 and site_button.is_enabled()


def test_admin_builds_activates_and_a_new_fit_names_the_version(page, own_demo):
    login(page, own_demo, "/admin")
    versions = page.locator("#references-table tbody tr")
    expect(versions).to_have_count(1)
    expect(versions.first).to_contain_text("Shipped reference (Straizys 2022)")
    expect(versions.first.locator(".badge-active")).to_have_text("active")

    page.evaluate(RECORD_MESSAGES)
    page.get_by_label("Version name").fill(NAME)
    expect(page.get_by_label("Reference cohort (Straizys 2022)")).to_be_checked()
    page.get_by_role("button", name="Build version").click()
    result = page.locator("#reference-job-result")
    expect(result).to_contain_text(f"Built “{NAME}”", timeout=JOB_DEADLINE_S * 1000)
    seen = page.evaluate("window.jobMessages")
    assert any(re.match(r"Building: \s*\d+ % · ", m) for m in seen), seen
    expect(page.locator("#reference-job")).to_contain_text("Building:  100 % · ")
    assert page.locator("#reference-job progress").evaluate("p => p.value") == 1
    expect(versions).to_have_count(2)
    site = versions.filter(has_text=NAME)
    expect(site).to_contain_text("17 trials (15 rated, 2 surgeons')")
    screenshot(page, "admin-reference-built")
    an_older_list_answered_late_is_dropped(page, own_demo)

    site.get_by_role("button", name=f"Activate {NAME}").click()
    expect(page.locator("#references-feedback")).to_have_text(
        f"“{NAME}” is active: new fits are projected on it."
    )
    expect(site.locator(".badge-active")).to_have_text("active")
    site.get_by_role("button", name=f"Re-analyse old trials against {NAME}").click()
    expect(result).to_contain_text(
        re.compile(r"Re-analysed ([1-9]\d*) of \1 trials; 0 failed\."),
        timeout=JOB_DEADLINE_S * 1000,
    )
    batch = page.locator("#reanalyses-table tbody tr")
    expect(batch).to_have_count(1)
    expect(batch.first).to_contain_text(NAME)
    expect(batch.first).to_contain_text("complete")
    batches = page.request.get(own_demo.url + "/api/v1/references/reanalyses").json()
    assert batches[0]["n_reanalysed"] == batches[0]["n_trials"] > 0
    assert batches[0]["n_failed"] == 0
    screenshot(page, "admin-reference-active")

    trials = page.request.get(own_demo.url + "/api/v1/trials?page_size=200").json()["items"]
    trial_id, subject_id = next((t["id"], t["subject_id"]) for t in trials if t["label"] == "F")
    fit_now(page, own_demo, trial_id)
    page.goto(f"{own_demo.url}/trial?id={trial_id}")
    provenance = page.locator("#provenance")
    expect(provenance).to_contain_text(f"Reference “{NAME}” (reference-", timeout=90_000)
    report = page.request.get(f"{own_demo.url}/api/v1/figures/trials/{trial_id}").json()
    assert report["reference_name"] == NAME
    screenshot(page, "trial-report-site-reference")

    page.goto(f"{own_demo.url}/subject?id={subject_id}")
    expect(page.locator("#report-meta")).to_contain_text(
        f"1 analysed trial · reference “{NAME}” (reference-", timeout=90_000
    )
