"""From a wheel install, in a real browser: the demo trainee records 12 incisions with the
emulated scalpel on the live page and the fitted report opens (the journey of
tests/e2e/test_live.py, against the fresh venv's server; only its stable selectors)."""

from __future__ import annotations

import pytest
from tests.e2e.conftest import DemoServer, screenshot
from tests.e2e.test_shell import login

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(900)]


def test_from_a_wheel_install_the_trainee_records_12_incisions_and_the_report_opens(
    page, wheel_demo: DemoServer
) -> None:  # type: ignore[no-untyped-def]
    login(page, wheel_demo, "trainee@forceskill.local")
    page.goto(wheel_demo.url + "/live")
    page.wait_for_selector("#port option[value='emulator']", state="attached")
    page.select_option("#port", "emulator")
    page.get_by_role("button", name="Start trial").click()
    page.wait_for_selector(".incision[data-index='1']", timeout=120_000)

    page.wait_for_url("**/trial?id=*", timeout=300_000)
    page.wait_for_selector("#report-body", state="visible", timeout=60_000)
    page.wait_for_function("() => document.body.innerText.includes('12 incisions')", timeout=60_000)
    screenshot(page, "wheel-live-report")
