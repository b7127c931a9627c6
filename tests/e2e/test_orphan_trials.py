"""No orphan trials, in a real browser at human speed: a station that closed its browser mid-trial
finds the recording on Live and resumes it to the end; the Trials list and the trial report stop
and discard a recording trial; and the server stops a recording nobody watches or uses, its
emulator process ending (checked by its pid)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import pytest
from tests.browser import csp_safe_wait_for_function
from tests.e2e.conftest import DemoServer, demo_env, serving_own_demo
from tests.e2e.live_support import api, stop_live_sessions
from tests.e2e.test_shell import login
from tests.processes import alive, children_named

pytestmark = pytest.mark.e2e

TRAINEE = "trainee@forceskill.local"
PLOTTED = "() => (document.getElementById('live-plot').data || [{ x: [] }])[0].x.length"
EMULATOR = "scalpel-emu"


def wait_until(condition: Callable[[], object], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


def new_page(browser):  # type: ignore[no-untyped-def]
    """A page in a fresh browser context (another browser window: no cookie of the first)."""
    context = browser.new_context(viewport={"width": 1280, "height": 800})
    page = context.new_page()
    csp_safe_wait_for_function(page)
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    return page, errors


def start_on_live_page(page, server: DemoServer) -> tuple[int, int]:  # type: ignore[no-untyped-def]
    """Start a trial on the emulator from the Live page and tare it at rest, as a trainee does;
    returns the trial's id and the new emulator's pid."""
    before = set(children_named(server.process.pid, EMULATOR))
    page.goto(server.url + "/live")
    page.wait_for_selector("#port option[value='emulator']", state="attached")
    page.select_option("#port", "emulator")
    page.get_by_role("button", name="Start trial").click()
    page.wait_for_function("() => document.getElementById('live-plot').data", timeout=30_000)
    page.wait_for_function(
        "() => document.querySelector('#connection .text').textContent.startsWith('Live')",
        timeout=30_000,
    )
    page.get_by_role("button", name="Tare").click()  # the emulated scalpel cuts once tared
    (pid,) = set(children_named(server.process.pid, EMULATOR)) - before
    return page.evaluate("() => window.forceskillLive.trial.id"), pid


def recordings(page) -> list[dict]:  # type: ignore[no-untyped-def]
    return api(page, "GET", "/ingest/recordings").json()


@pytest.mark.timeout(480)
def test_closing_the_browser_mid_trial_then_resuming_on_live_completes_the_trial(
    page, browser, demo_server
):
    login(page, demo_server, TRAINEE)
    trial_id, pid = start_on_live_page(page, demo_server)
    page.wait_for_selector(".incision[data-index='1']", timeout=120_000)
    page.context.close()  # the browser is closed mid-trial

    again, errors = new_page(browser)
    try:
        login(again, demo_server, TRAINEE)
        again.goto(demo_server.url + "/live")
        row = again.locator(f"#recordings li[data-trial='{trial_id}']")
        row.wait_for(timeout=30_000)
        assert "started by you" in row.inner_text()
        assert alive(pid)  # the session kept reading meanwhile
        row.locator("[data-action='resume']").click()
        again.wait_for_url(f"**/live?trial={trial_id}")
        assert again.locator("#recordings").is_hidden()
        again.wait_for_function(f"({PLOTTED})() > 30", timeout=30_000)
        first = again.evaluate(PLOTTED)
        again.wait_for_function(f"() => ({PLOTTED})() > {first}", timeout=30_000)  # it goes on
        again.wait_for_url(f"**/trial?id={trial_id}", timeout=240_000)  # complete and fitted
        again.wait_for_selector("#report-body", state="visible", timeout=60_000)
        assert "12 incisions" in again.locator("body").inner_text()
        wait_until(lambda: not alive(pid), 30, "the emulator to end with the trial")
    finally:
        stop_live_sessions(again, trial_id)
        again.context.close()
    assert errors == []


@pytest.mark.timeout(240)
def test_the_trials_list_stops_and_the_trial_report_discards_a_recording_trial(page, demo_server):
    login(page, demo_server, TRAINEE)
    trial_id, pid = start_on_live_page(page, demo_server)
    try:
        page.goto(demo_server.url + "/trials")
        cell = page.locator(f"tr[data-trial='{trial_id}'] .recording-controls")
        cell.locator("[data-action='stop']").click()
        # the list is drawn again, then its controls are filled in once the recordings arrive:
        # the Stop goes with the old list, the stopped trial's Discard comes with the new one
        cell.locator("[data-action='stop']").wait_for(state="detached")
        cell.locator("[data-action='discard']").wait_for()
        assert cell.locator("[data-action='stop']").count() == 0  # stopped: Resume, Discard
        (row,) = [r for r in recordings(page) if r["trial_id"] == trial_id]
        assert row["state"] == "stopped" and not row["live"]
        wait_until(lambda: not alive(pid), 30, "the emulator to end on Stop")

        page.goto(f"{demo_server.url}/trial?id={trial_id}")
        panel = page.locator("#recording-panel")
        panel.locator("[data-action='discard']").click()
        confirm = panel.locator(".recording-confirm")
        assert f"Discard trial {row['trial_label']}" in confirm.inner_text()
        panel.locator("[data-action='keep']").click()  # kept: nothing is deleted
        assert api(page, "GET", f"/trials/{trial_id}").ok
        panel.locator("[data-action='discard']").click()
        panel.locator("[data-action='confirm-discard']").click()
        page.wait_for_url("**/trials")
        assert api(page, "GET", f"/trials/{trial_id}").status == 404
        page.wait_for_function(  # the list is shown (or says there are no trials)
            "() => { const s = document.getElementById('trials-status');"
            " return s.hidden || !s.textContent.startsWith('Loading'); }"
        )
        assert page.locator(f"tr[data-trial='{trial_id}']").count() == 0
    finally:
        stop_live_sessions(page, trial_id)


@pytest.fixture(scope="module")
def quick_abandon_server(
    tmp_path_factory: pytest.TempPathFactory, demo_server
) -> Iterator[DemoServer]:
    """The demo with FORCESKILL_ABANDONED_AFTER_S at its least (5 s)."""
    with serving_own_demo(
        demo_server, tmp_path_factory.mktemp("abandon"), demo_env(FORCESKILL_ABANDONED_AFTER_S="5")
    ) as server:
        yield server


@pytest.mark.timeout(420)
def test_the_server_stops_a_trial_left_without_viewer_and_its_emulator_exits(
    page, browser, quick_abandon_server
):
    server = quick_abandon_server
    login(page, server, TRAINEE)
    before = set(children_named(server.process.pid, EMULATOR))
    page.goto(server.url + "/live")
    page.wait_for_selector("#port option[value='emulator']", state="attached")
    page.select_option("#port", "emulator")
    page.get_by_role("button", name="Start trial").click()  # not tared: the scalpel rests
    page.wait_for_function(
        "() => document.querySelector('#connection .text').textContent.startsWith('Live')",
        timeout=30_000,
    )
    trial_id = page.evaluate("() => window.forceskillLive.trial.id")
    (pid,) = set(children_named(server.process.pid, EMULATOR)) - before
    page.context.close()

    again, errors = new_page(browser)
    try:
        login(again, server, TRAINEE)  # the Trials list: no live viewer of the trial
        wait_until(
            lambda: any(r["state"] == "stopped" for r in recordings(again)), 60, "the server's stop"
        )
        wait_until(lambda: not alive(pid), 30, "the emulator process to exit")
        (row,) = [r for r in recordings(again) if r["trial_id"] == trial_id]
        assert row["samples"] > 0 and "no live viewer" in row["ended_reason"]
        again.goto(server.url + "/live")
        listed = again.locator(f"#recordings li[data-trial='{trial_id}']")
        listed.wait_for(timeout=30_000)
        assert "stopped by the server" in listed.inner_text()
        listed.locator("[data-action='discard']").click()
        listed.locator("[data-action='confirm-discard']").click()
        again.locator("#recordings").wait_for(state="hidden")
        assert api(again, "GET", f"/trials/{trial_id}").status == 404
    finally:
        stop_live_sessions(again, trial_id)
        again.context.close()
    assert errors == []
