"""A campaign's consensus as the cohort's criterion in a real browser (issue 24 item 1): the
instructor chooses their campaign in the criterion form on the cohort page, a rater's final
rating completes the trial's consensus, and the cohort page shows the trainee proficient with
the event recorded. Its own demo server: it adds a rater account, trials and a criterion."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest
from tests.e2e.conftest import DemoServer, demo_env, serving_own_demo
from tests.e2e.live_support import api
from tests.e2e.test_progression import GOOD, INSTRUCTOR, _fitted_trial, _open_cohort
from tests.e2e.test_shell import login

from forceskill.services.demo import DEMO_COHORT, DEMO_SUBJECT

pytestmark = pytest.mark.e2e

ADMIN = "admin@forceskill.local"
RATER, RATER_PASSWORD = "rater@forceskill.local", "consensus rater passphrase"
OSATS = (
    "respect_for_tissue", "time_and_motion", "instrument_handling", "knowledge_of_instruments",
    "use_of_assistants", "flow_of_operation", "knowledge_of_procedure",
)  # fmt: skip


def _client(server: DemoServer, email: str) -> httpx.Client:
    """An API client logged in as ``email``, with its CSRF token."""
    client = httpx.Client(base_url=server.url + "/api/v1", timeout=120)
    login = client.post("/auth/login", json={"email": email, "password": server.passwords[email]})
    assert login.status_code == 200, login.text
    client.headers["X-CSRF-Token"] = login.json()["csrf_token"]
    return client


@pytest.fixture(scope="module")
def own_demo(tmp_path_factory: pytest.TempPathFactory, demo_server) -> Iterator[DemoServer]:
    with serving_own_demo(
        demo_server, tmp_path_factory.mktemp("consensus-demo"), demo_env()
    ) as server:
        admin = _client(server, ADMIN)
        body = {"email": RATER, "display_name": "Consensus rater", "role": "rater",
                "password": RATER_PASSWORD}  # fmt: skip
        made = admin.post("/users", json=body)
        admin.close()
        assert made.status_code == 201, made.text
        server.passwords[RATER] = RATER_PASSWORD
        yield server


@pytest.mark.timeout(300)
def test_a_campaigns_consensus_set_on_the_cohort_page_makes_a_trainee_proficient(page, own_demo):
    login(page, own_demo, INSTRUCTOR)
    cohort_id = next(c["id"] for c in api(page, "GET", "/cohorts").json()
                     if c["name"] == DEMO_COHORT)  # fmt: skip
    subjects = api(page, "GET", f"/subjects?cohort_id={cohort_id}").json()["items"]
    subject_id = next(s["id"] for s in subjects if s["code"] == DEMO_SUBJECT)
    trial_id = _fitted_trial(page, subject_id, GOOD)  # fitted before the criterion: unjudged
    raters = api(page, "GET", "/campaigns/raters").json()
    rater_id = next(r["id"] for r in raters if r["display_name"] == "Consensus rater")
    made = api(page, "POST", "/campaigns", {
        "name": "Consensus block", "form": "osats", "trial_ids": [trial_id],
        "rater_ids": [rater_id], "ratings_per_trial": 1, "seed": 11,
    })  # fmt: skip
    assert made.status == 201, made.text()
    campaign_id = made.json()["id"]

    _open_cohort(page, own_demo)
    page.select_option("#criterion-campaign", str(campaign_id))
    page.fill("#criterion-consensus", "2")
    page.fill("#criterion-threshold", "")  # no score part: the consensus alone
    page.fill("#criterion-streak", "1")
    page.get_by_role("button", name="Save criterion").click()
    page.wait_for_selector("#criterion-status:text('Saved as version 1')")
    page.wait_for_selector("#criterion-summary:text('Version 1')")  # the section drawn anew
    summary = page.locator("#criterion-summary").inner_text()
    assert 'consensus rating of at least 2 in campaign "Consensus block"' in summary
    saved = api(page, "GET", f"/progression/cohorts/{cohort_id}/criterion").json()["current"]
    assert saved["rule"]["score"] is None
    assert saved["rule"]["campaign"]["campaign_id"] == campaign_id

    rater = _client(own_demo, RATER)
    item = rater.get(f"/campaigns/{campaign_id}/next").json()["item"]
    final = rater.post(f"/campaigns/{campaign_id}/ratings", json={
        "item": item, "scores": dict.fromkeys(OSATS, 5), "final": True})  # fmt: skip
    rater.close()
    assert final.status_code == 200, final.text
    _open_cohort(page, own_demo)
    row = page.locator(f"#progression-table tr[data-subject='{subject_id}']")
    assert row.locator(".proficient").inner_text() == "yes"
    recorded = page.locator("#progression-events li[data-kind='proficient']")
    assert "reached proficiency at judged trial 1 under version 1" in recorded.inner_text()
