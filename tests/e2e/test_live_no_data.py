"""Nothing fails silently on the live page: a scalpel port that sends nothing (a real
pseudo-terminal, allowed through FORCESKILL_SERIAL_PORTS) is named in a warning, the session stops
by itself, "Live" never turns green, and the empty trial can be discarded without costing the
trainee an attempt number."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from tests.e2e.conftest import DemoServer, demo_env, screenshot, serving_own_demo
from tests.e2e.live_support import api, silent_pty, stop_live_sessions
from tests.e2e.test_shell import login

pytestmark = pytest.mark.e2e

TRAINEE = "trainee@forceskill.local"
TRIAL = "() => window.forceskillLive.trial"
DISCARD_SAID = (
    "() => document.getElementById('setup-status').textContent"
    ".includes('does not count as an attempt')"
)
STARTED_OR_REFUSED = (
    "() => !document.getElementById('live').hidden"
    " || document.getElementById('setup-status').classList.contains('error')"
)


@pytest.fixture(scope="module")
def silent_port() -> Iterator[str]:
    with silent_pty() as path:
        yield path


@pytest.fixture(scope="module")
def port_server(tmp_path_factory, silent_port, demo_server) -> Iterator[DemoServer]:  # type: ignore[no-untyped-def]
    """A demo of its own (its trainee starts with no trials) that allows the silent port."""
    with serving_own_demo(
        demo_server,
        tmp_path_factory.mktemp("demo-ports"),
        demo_env(FORCESKILL_SERIAL_PORTS=silent_port),
    ) as server:
        yield server


def start_on(page, server: DemoServer, port: str) -> None:  # type: ignore[no-untyped-def]
    page.goto(server.url + "/live")
    page.wait_for_selector(f"#port option[value='{port}']", state="attached")
    page.select_option("#port", port)
    page.locator("#start").click()
    page.wait_for_function(STARTED_OR_REFUSED, timeout=90_000)
    assert page.evaluate(TRIAL), page.locator("#setup-status").inner_text()


@pytest.mark.timeout(240)
def test_a_silent_port_is_named_in_a_warning_and_the_session_stops(page, port_server, silent_port):
    login(page, port_server, TRAINEE)
    start_on(page, port_server, silent_port)
    trial = page.evaluate(TRIAL)
    try:
        problem = page.locator("#problem")
        problem.wait_for(state="visible", timeout=30_000)
        assert silent_port in problem.inner_text()
        assert "nothing" in problem.inner_text()
        assert not page.locator("#connection").inner_text().startswith("Live")
        screenshot(page, "live-no-data")

        # the watchdog's stop: the banner says so and offers the discard
        page.wait_for_function(
            "() => document.getElementById('problem').dataset.kind === 'stopped'", timeout=60_000
        )
        assert page.locator("#connection").inner_text() == "Recording stopped"
        assert page.locator("#discard-trial").is_visible()
        sessions = api(page, "GET", f"/ingest/sessions?trial_id={trial['id']}").json()
        assert [s["state"] for s in sessions] == ["failed"]
        assert page.evaluate("() => window.forceskillLive.t.length") == 0
    finally:
        stop_live_sessions(page, trial["id"])
        api(page, "POST", f"/trials/{trial['id']}/discard")


@pytest.mark.timeout(240)
def test_the_empty_trial_is_discarded_and_the_next_trial_keeps_attempt_1(
    page, port_server, silent_port
):
    login(page, port_server, TRAINEE)
    start_on(page, port_server, silent_port)
    empty = page.evaluate(TRIAL)
    assert empty["attempt"] == 1
    page.locator("#discard-trial").wait_for(state="visible", timeout=30_000)
    page.locator("#discard-trial").click()  # while the session may still be running
    page.wait_for_url("**/live?discarded=*", timeout=30_000)
    # the page says so once its script has run, which is after the load event under load
    page.wait_for_function(DISCARD_SAID, timeout=30_000)
    assert api(page, "GET", f"/trials/{empty['id']}").status == 404

    start_on(page, port_server, "emulator")
    trial = page.evaluate(TRIAL)
    try:
        assert trial["attempt"] == 1
        assert trial["label"] == empty["label"]
        page.wait_for_function(
            "() => document.querySelector('#connection .text').textContent === 'Live'",
            timeout=60_000,
        )
    finally:
        stop_live_sessions(page, trial["id"])
