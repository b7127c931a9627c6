"""Issue 21 row 4, in real chromium: a trial label written as a link shows on the subject
page's plots as the text it is, and plotly draws no <a> element from it (a demo server of its
own, since this adds a trial with a hostile label)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from tests.e2e.conftest import DemoServer, demo_env, screenshot, serving_own_demo

pytestmark = pytest.mark.e2e

INSTRUCTOR = "instructor@forceskill.local"
LABEL = '<a href="https://evil.example/">x</a>'
SETTLED = (
    "() => document.querySelector('#report-status').hidden"
    " || document.querySelector('#report-status').classList.contains('error')"
)
# Every figure of the page: its <a> elements, and whether some text of it reads LABEL.
PLOTS = """(label) => [...document.querySelectorAll('.figure[data-rendered] svg.main-svg')]
  .map((svg) => ({
    figure: svg.closest('.figure').id,
    links: [...svg.querySelectorAll('a')].map((a) => a.outerHTML.slice(0, 120)),
    shown: [...svg.querySelectorAll('text')].some((t) => t.textContent.includes(label)),
  }))"""


@pytest.fixture(scope="module")
def own_demo(tmp_path_factory: pytest.TempPathFactory, demo_server) -> Iterator[DemoServer]:
    with serving_own_demo(
        demo_server, tmp_path_factory.mktemp("plot-text-demo"), demo_env()
    ) as server:
        yield server


def test_a_label_written_as_a_link_is_text_on_the_subject_plots(page, own_demo):
    page.expected_errors.append("status of 409")  # the page's first answer: fit_needed
    page.goto(own_demo.url + "/login")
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
        api + "/trials", data={"subject_id": source["subject_id"], "label": LABEL}, headers=csrf
    )
    assert created.status == 201, created.text()
    profiles = [i["force_normalised"] for i in incisions]
    uploaded = page.request.put(
        f"{api}/trials/{created.json()['id']}/incisions",
        data={"profiles": profiles},
        headers=csrf,
    )
    assert uploaded.status == 200, uploaded.text()
    job = page.request.post(f"{api}/trials/{created.json()['id']}/fit", headers=csrf).json()
    while job["state"] in ("queued", "running"):  # the fit job, followed to its end
        page.wait_for_timeout(500)
        job = page.request.get(f"{api}/jobs/{job['id']}").json()
    assert job["state"] == "succeeded", job

    page.goto(f"{own_demo.url}/subject?id={source['subject_id']}")
    page.wait_for_function(SETTLED, timeout=240_000)
    assert page.locator("#report-status").is_hidden(), page.locator("#report-status").inner_text()
    page.wait_for_selector("#fig-feature-curve[data-rendered] svg.main-svg")
    plots = page.evaluate(PLOTS, LABEL)
    screenshot(page, "plot-text-subject")
    assert plots, "no figure was drawn"
    assert [p for p in plots if p["links"]] == [], "plotly drew a link from the label"
    shown = {p["figure"] for p in plots if p["shown"]}
    assert "fig-feature-curve" in shown, plots  # its trial axis names every trial
