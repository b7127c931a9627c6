"""A trial not yet fitted: its report page fits it as a job, shows the job's progress, then the
report (a real browser on a demo server of its own, since this adds a trial)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from tests.e2e.conftest import DemoServer, demo_env, serving_own_demo

pytestmark = pytest.mark.e2e

INSTRUCTOR = "instructor@forceskill.local"
READY = "document.querySelector('#report-status').hidden"
FAILED = "document.querySelector('#report-status').classList.contains('error')"
RECORD_STATUS = """() => document.addEventListener("DOMContentLoaded", () => {
  window.statusTexts = [];
  const target = document.getElementById("report-status");
  new MutationObserver(() => window.statusTexts.push(target.textContent))
    .observe(target, { childList: true, characterData: true, subtree: true });
})"""


@pytest.fixture(scope="module")
def own_demo(tmp_path_factory: pytest.TempPathFactory, demo_server) -> Iterator[DemoServer]:
    with serving_own_demo(demo_server, tmp_path_factory.mktemp("jobs-demo"), demo_env()) as server:
        yield server


def test_an_unfitted_trial_is_fitted_as_a_job_with_its_progress_shown(page, own_demo):
    page.expected_errors.append("status of 409")  # the report's first answer: fit_needed
    page.goto(own_demo.url + "/trials")
    page.wait_for_url("**/login**")
    page.get_by_label("Email").fill(INSTRUCTOR)
    page.get_by_label("Password").fill(own_demo.passwords[INSTRUCTOR])
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url("**/trials")
    api = own_demo.url + "/api/v1"
    csrf = {"X-CSRF-Token": page.request.get(api + "/auth/status").json()["user"]["csrf_token"]}
    trials = page.request.get(api + "/trials?page_size=200").json()["items"]
    source = next(t for t in trials if t["label"] == "B")
    incisions = page.request.get(f"{api}/trials/{source['id']}/incisions").json()
    created = page.request.post(
        api + "/trials", data={"subject_id": source["subject_id"]}, headers=csrf
    )
    assert created.status == 201, created.text()
    trial_id = created.json()["id"]
    profiles = [i["force_normalised"] for i in incisions]
    uploaded = page.request.put(
        f"{api}/trials/{trial_id}/incisions", data={"profiles": profiles}, headers=csrf
    )
    assert uploaded.status == 200, uploaded.text()
    assert page.request.get(f"{api}/trials/{trial_id}/fit").status == 409  # not fitted yet

    page.add_init_script(script=f"({RECORD_STATUS})()")
    page.goto(f"{own_demo.url}/trial?id={trial_id}")
    page.wait_for_function(f"{READY} || {FAILED}", timeout=180_000)
    assert not page.evaluate(FAILED), page.locator("#report-status").inner_text()
    shown = page.evaluate("window.statusTexts")
    assert any(text.startswith("Fitting the force model: ") for text in shown), shown
    assert page.locator("#fig-model").get_attribute("data-rendered") == "true"
    fit = page.request.get(f"{api}/trials/{trial_id}/fit")
    assert fit.status == 200, fit.text()
    again = page.request.post(f"{api}/trials/{trial_id}/fit", headers=csrf)
    assert again.status == 202 and again.json()["state"] == "succeeded"
