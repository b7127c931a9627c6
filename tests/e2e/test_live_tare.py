"""Issue 22, the trainee's second session, at human speed: the page leads the trainee (hands
off, countdown, tare, "cut now"); the emulated trainee cuts only once tared; a Tare pressed
while the blade is loaded is refused with the reason and zeroes nothing, the readout keeps
showing the trace's value, and the trial still completes and reaches its report."""

from __future__ import annotations

import pytest
from tests.e2e.test_shell import login

pytestmark = pytest.mark.e2e

LAST_FORCE = (
    "() => { const f = (window.forceskillLive || {}).force || [];"
    " return f.length ? f[f.length - 1] : null; }"
)
COACH = "#tare-coach"


@pytest.mark.timeout(480)
def test_a_tare_under_load_is_refused_and_the_trial_still_completes(page, demo_server):
    page.expected_errors.append("status of 409")  # the refused tare, which the test presses
    login(page, demo_server, "trainee@forceskill.local")
    page.goto(demo_server.url + "/live")
    page.wait_for_selector("#port option[value='emulator']", state="attached")
    page.select_option("#port", "emulator")
    page.get_by_role("button", name="Start trial").click()

    # the page leads: hands off and a countdown, then the tare at rest, then "cut now"
    page.wait_for_selector(f"{COACH}[data-step='hands-off']", timeout=30_000)
    assert "Hands off" in page.locator(COACH).inner_text()
    page.wait_for_selector(f"{COACH}[data-step='cut']", timeout=30_000)
    assert "Cut now" in page.locator(COACH).inner_text()

    # wait for the live force to show the cut's load (not for a time), then press Tare
    page.wait_for_function(f"({LAST_FORCE})() > 1.5", timeout=60_000)
    with page.expect_response(lambda r: r.url.endswith("/tare")) as answer:
        page.locator("#tare").click()
    assert answer.value.status == 409
    assert answer.value.json()["error"]["code"] == "tare_refused"
    page.wait_for_selector(f"{COACH}[data-step='refused']", timeout=10_000)
    said = page.locator(COACH).inner_text()
    assert "Not zeroed" in said and "pressed or still moving" in said

    # nothing was zeroed: the trial goes on to its 12 incisions and its report
    page.wait_for_url("**/trial?id=*", timeout=400_000)
    page.wait_for_selector("#report-body", state="visible", timeout=60_000)
    assert "12 incisions" in page.locator("body").inner_text()


METER_AT = """async (force) => {
  const { ForceMeter } = await import("/static/js/live-meter.js");
  const meter = new ForceMeter(document.body.appendChild(document.createElement("section")));
  meter.configure({ low: 1, high: 3, source: "test" }, null, "full");
  meter.scale(5);
  meter.update(force, force);
  return [meter.number.textContent, meter.words.textContent, meter.root.dataset.level];
}"""


@pytest.mark.parametrize(
    ("force", "shown"),
    [
        (-4.17, ["-4.17", "Below zero: lift the blade and tare", "negative"]),  # issue 22
        (0.004, ["0.00", "At rest", "below"]),
        (-0.05, ["-0.05", "At rest", "below"]),
        (2.0, ["2.00", "In the surgeons' range", "band"]),
    ],
)
def test_the_readout_shows_the_traces_value_with_its_sign(page, demo_server, force, shown):
    login(page, demo_server, "trainee@forceskill.local")
    page.goto(demo_server.url + "/live")
    assert page.evaluate(METER_AT, force) == shown
