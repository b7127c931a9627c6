"""The live page's alarm cue in a real browser: when the emulated scalpel's force crosses the
alarm an instructor set for the subject, the force meter turns to its alarm state and (with the
sound cue turned on) a tone is started; the page at desktop and tablet sizes is photographed."""

from __future__ import annotations

import pytest
from tests.e2e.conftest import screenshot
from tests.e2e.live_support import api, stop_live_sessions
from tests.e2e.test_shell import login

pytestmark = pytest.mark.e2e

INSTRUCTOR = "instructor@forceskill.local"
ALARM_N = 2.0  # the demo's replayed trial peaks at 3-5 N in every incision
METER = "#force-meter"
# The meter in its alarm state: the attribute, the words and the vermillion bar, all at once.
ALARM_SHOWN = """() => {
  const meter = document.getElementById("force-meter");
  const fill = getComputedStyle(meter.querySelector(".meter-fill")).backgroundColor;
  return meter.dataset.alarm === "over" && meter.dataset.level === "alarm"
    && document.getElementById("meter-state").textContent.includes("ease off")
    && fill === "rgb(213, 94, 0)";
}"""
BEEPS = "(n) => Number(document.getElementById('sound-toggle').dataset.beeps) >= n"


@pytest.mark.timeout(300)
def test_the_alarm_colour_and_sound_fire_when_the_force_crosses_the_alarm(page, demo_server):
    login(page, demo_server, INSTRUCTOR)
    page.goto(demo_server.url + "/live")
    page.wait_for_selector("#port option[value='emulator']", state="attached")
    with page.expect_response(lambda r: "/api/v1/subjects/" in r.url):  # its alarm is shown
        page.select_option("#subject", label="DEMO-01")
    subject_id = int(page.locator("#subject").input_value())
    before = api(page, "GET", f"/subjects/{subject_id}").json()["force_alarm_n"]
    page.fill("#alarm", str(ALARM_N))
    page.select_option("#port", "emulator")
    page.locator("#start").click()
    page.wait_for_function("() => window.forceskillLive.trial && window.forceskillLive.trial.id")
    trial = page.evaluate("() => window.forceskillLive.trial")
    try:
        page.locator("#sound-toggle").click()  # the user's gesture that lets the page sound
        assert page.locator("#sound-toggle").get_attribute("aria-pressed") == "true"
        page.wait_for_function(ALARM_SHOWN, timeout=60_000)
        page.wait_for_function(BEEPS, arg=1, timeout=60_000)
        assert int(page.locator(METER).get_attribute("data-crossings")) >= 1

        # the force falls back between cuts: the meter leaves the alarm state, the next cut
        # crosses again and sounds again
        page.wait_for_selector(f"{METER}[data-alarm='under']", timeout=60_000)
        page.wait_for_function(BEEPS, arg=2, timeout=60_000)

        page.wait_for_selector(".incision[data-index='2']", timeout=120_000)
        page.set_viewport_size({"width": 1440, "height": 900})
        screenshot(page, "live-1440x900")
        page.set_viewport_size({"width": 1024, "height": 768})
        screenshot(page, "live-1024x768")
    finally:
        stop_live_sessions(page, trial["id"])
        api(page, "PATCH", f"/subjects/{subject_id}", {"force_alarm_n": before})
