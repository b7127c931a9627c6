"""A trainee who meets the cohort's criterion k times in a row shows as proficient on their
subject report and on the cohort page, and a relapse afterwards raises an alert for the
instructor; the trainee rates a trial of theirs and sees it beside the model (a real browser on
a demo server of its own, since this adds trials and a criterion)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from tests.e2e.conftest import DemoServer, demo_env, serving_own_demo
from tests.e2e.live_support import api
from tests.e2e.test_shell import login

from forceskill import reference_data
from forceskill.services.demo import DEMO_COHORT, DEMO_SUBJECT

pytestmark = pytest.mark.e2e

INSTRUCTOR = "instructor@forceskill.local"
TRAINEE = "trainee@forceskill.local"
READY = "() => document.querySelector('#report-status').hidden"
# copies of reference trials: as new trials the pre-specified 1-NN finds the trial itself, so
# the evidence answers their consensus, 2.25 and 0.0 (0-3)
GOOD, BAD = "E", "F"
CRITERION = {
    "score": {"threshold": 2.0},
    "streak": 2,
    "acceptable": 0.1,
    "unacceptable": 0.5,
    "limit": 2.0,
    "stuck_window": 3,
}


@pytest.fixture(scope="module")
def own_demo(tmp_path_factory: pytest.TempPathFactory, demo_server) -> Iterator[DemoServer]:
    with serving_own_demo(
        demo_server, tmp_path_factory.mktemp("progression-demo"), demo_env()
    ) as server:
        yield server


def _profiles(label: str) -> list[list[float]]:
    trial = next(t for t in reference_data.load_trials() if t.label == label)
    return [[float(f) for f in p] for p in trial.profiles]


def _fitted_trial(page, subject_id: int, label: str) -> int:  # type: ignore[no-untyped-def]
    """A trial of the reference trial ``label``'s profiles, uploaded and fitted as a job."""
    created = api(page, "POST", "/trials", {"subject_id": subject_id})
    assert created.status == 201, created.text()
    trial_id = created.json()["id"]
    body = {"unit": "normalised", "sample_rate_hz": 30.0, "profiles": _profiles(label)}
    uploaded = api(page, "PUT", f"/trials/{trial_id}/incisions", body)
    assert uploaded.status == 200, uploaded.text()
    job = api(page, "POST", f"/trials/{trial_id}/fit").json()
    while job["state"] in ("queued", "running"):  # the fit job, followed to its end
        page.wait_for_timeout(200)
        job = api(page, "GET", f"/jobs/{job['id']}").json()
    assert job["state"] == "succeeded", job
    return trial_id


def _open_cohort(page, server) -> None:  # type: ignore[no-untyped-def]
    page.goto(server.url + "/cohort")
    page.wait_for_selector(f"#filter-cohort option:text('{DEMO_COHORT}')", state="attached")
    page.select_option("#filter-cohort", label=DEMO_COHORT)
    page.wait_for_selector("#progression-table")


@pytest.mark.timeout(300)
def test_proficient_after_k_in_a_row_then_a_relapse_alerts_the_instructor(page, browser, own_demo):
    login(page, own_demo, INSTRUCTOR)
    cohorts = api(page, "GET", "/cohorts").json()
    cohort_id = next(c["id"] for c in cohorts if c["name"] == DEMO_COHORT)
    subjects = api(page, "GET", f"/subjects?cohort_id={cohort_id}").json()["items"]
    subject_id = next(s["id"] for s in subjects if s["code"] == DEMO_SUBJECT)

    # the instructor sets the criterion on the cohort page; too few experts: no features
    _open_cohort(page, own_demo)
    assert "needs at least 15 experts'" in page.locator("#criterion-features-note").inner_text()
    assert page.locator("#criterion-feature-energy").is_disabled()
    page.fill("#criterion-threshold", "2")
    page.fill("#criterion-streak", "2")
    page.fill("#criterion-p0", "0.1")
    page.fill("#criterion-p1", "0.5")
    page.fill("#criterion-alpha", "0.05")
    page.fill("#criterion-horizon", "20")
    page.get_by_role("button", name="Save criterion").click()
    page.wait_for_selector("#criterion-status:text('Saved as version 1')")
    saved = api(page, "GET", f"/progression/cohorts/{cohort_id}/criterion").json()["current"]
    assert saved["rule"]["score"]["threshold"] == 2 and saved["streak"] == 2
    limit = saved["limits"]["cusum"]["limit"]

    ids = [_fitted_trial(page, subject_id, label) for label in (BAD, GOOD, GOOD)]
    # proficient at the second success in a row

    trainee_context = browser.new_context()
    trainee = trainee_context.new_page()
    try:
        login(trainee, own_demo, TRAINEE)
        trainee.goto(own_demo.url + "/subject")
        trainee.wait_for_selector("#progression-reading li")
        reading = trainee.locator("#progression-reading").inner_text()
        assert "Proficient since trial" in reading and "(judged trial 3)" in reading
        trainee.wait_for_selector("#fig-progress-cusum[data-rendered]")
        assert trainee.locator("#progression-alerts").is_hidden()
        # the trainee rates their first trial on its report: self against model and raters
        trainee.goto(f"{own_demo.url}/trial?id={ids[0]}")
        trainee.select_option("#self-score", "1")
        trainee.get_by_role("button", name="Save my rating").click()
        trainee.wait_for_selector("#self-status:text('Saved.')")
        assert "rated this trial 1 of 3" in trainee.locator("#self-text").inner_text()
        trainee.goto(own_demo.url + "/subject")
        trainee.wait_for_selector("#fig-progress-self-assessment[data-rendered]")
    finally:
        trainee_context.close()
    _open_cohort(page, own_demo)
    row = page.locator(f"#progression-table tr[data-subject='{subject_id}']")
    assert row.locator(".proficient").inner_text() == "yes"
    assert row.locator("td.num").nth(1).inner_text() == "3"
    assert row.locator(".relapsed").inner_text() == "no"

    # failures after proficiency: each adds ln(0.5/0.1) = 1.61 to the restarted CUSUM
    relapse = None
    while relapse is None:
        _fitted_trial(page, subject_id, BAD)
        tests = api(page, "GET", f"/progression/subjects/{subject_id}").json()["tests"]
        relapse = tests["relapse_at"]
        assert tests["cusum"]["score"][-1] < limit or relapse is not None
    _open_cohort(page, own_demo)
    assert row.locator(".relapsed").inner_text() == "yes"
    alert = page.locator("#progression-alerts li[data-kind='relapse']")
    assert f"trial {relapse['label']}" in alert.inner_text()
    # both stored as events under version 1, shown beside the alerts
    recorded = page.locator("#progression-events li")
    assert [recorded.nth(i).get_attribute("data-kind") for i in range(2)] == [
        "proficient",
        "relapse",
    ]
    assert "reached proficiency at judged trial 3 under version 1" in recorded.nth(0).inner_text()
    assert f"relapsed at judged trial {relapse['number']}" in recorded.nth(1).inner_text()
    page.goto(f"{own_demo.url}/subject?id={subject_id}")
    page.wait_for_selector("#progression-alerts li[data-kind='relapse']")
    assert "Relapse" in page.locator("#progression-reading").inner_text()
    assert page.locator("#progression-events li[data-kind='relapse']").count() == 1
    # the cohort pages' figures computed in the server's worker are done before it stops
    _open_cohort(page, own_demo)
    page.wait_for_function(READY, timeout=240_000)
