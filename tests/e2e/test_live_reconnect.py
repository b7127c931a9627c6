"""The live page after its socket drops: it reconnects by itself (bounded back-off), says so, and
the trace shows the time it missed as a shaded gap instead of joining the line across it."""

from __future__ import annotations

import pytest
from tests.e2e.live_support import api, stop_live_sessions
from tests.e2e.test_shell import login

pytestmark = pytest.mark.e2e

LIVE = "() => document.querySelector('#connection .text').textContent.startsWith('Live')"
GAP_DRAWN = """() => {
  const live = window.forceskillLive;
  const shapes = document.getElementById("live-plot").layout.shapes || [];
  return live.force.includes(null)
    && shapes.some((s) => s.yref === "paper" && s.x1 > s.x0);
}"""
RECONNECTED = (
    "() => document.querySelector('#connection .text').textContent === 'Live (reconnected)'"
)


@pytest.mark.timeout(300)
def test_the_page_reconnects_after_a_drop_and_shows_the_gap(page, demo_server):
    login(page, demo_server, "trainee@forceskill.local")
    page.goto(demo_server.url + "/live")
    page.wait_for_selector("#port option[value='emulator']", state="attached")
    page.select_option("#port", "emulator")
    page.locator("#start").click()
    page.wait_for_function("() => window.forceskillLive.trial && window.forceskillLive.trial.id")
    trial = page.evaluate("() => window.forceskillLive.trial")
    try:
        page.wait_for_function(LIVE, timeout=60_000)
        assert page.evaluate("() => window.forceskillLive.gaps.length") == 0
        # the connection goes away under the page (as when the Wi-Fi drops)
        page.evaluate("() => window.forceskillLive.socket.socket.close()")
        page.wait_for_function(RECONNECTED, timeout=60_000)
        assert page.evaluate("() => window.forceskillLive.socket.reconnects") == 1
        # checked on every frame: the shaded gap is drawn and the line is broken (a null
        # force where the samples stop), before the 10 s window moves past it
        page.wait_for_function(GAP_DRAWN, polling="raf", timeout=30_000)
        assert page.evaluate("() => window.forceskillLive.gapCount") == 1
    finally:
        stop_live_sessions(page, trial["id"])


@pytest.mark.timeout(300)
def test_signing_out_ends_the_live_view_without_retrying(page, demo_server):
    page.expected_errors.append("status of 401")  # the status poll after the logout
    login(page, demo_server, "trainee@forceskill.local")
    page.goto(demo_server.url + "/live")
    page.wait_for_selector("#port option[value='emulator']", state="attached")
    page.select_option("#port", "emulator")
    page.locator("#start").click()
    page.wait_for_function("() => window.forceskillLive.trial && window.forceskillLive.trial.id")
    trial = page.evaluate("() => window.forceskillLive.trial")
    page.wait_for_function(LIVE, timeout=60_000)
    assert api(page, "POST", "/auth/logout").ok  # the session ends: its socket is closed (4401)
    page.wait_for_function(
        "() => document.getElementById('problem').dataset.kind === 'refused'", timeout=30_000
    )
    assert page.locator("#connection").inner_text() == "Signed out"
    assert "log in again" in page.locator("#problem").inner_text()
    assert page.locator("#discard-trial").is_hidden()
    assert page.evaluate("() => window.forceskillLive.socket.reconnects") == 0
    # clean up as the trainee again: the emulator must not keep streaming into the trial
    login(page, demo_server, "trainee@forceskill.local")
    stop_live_sessions(page, trial["id"])
