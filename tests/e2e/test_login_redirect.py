"""Finding 11 (issue 10): after login, ``next`` may only lead to a path on this site."""

from __future__ import annotations

from urllib.parse import urlsplit

import pytest

pytestmark = pytest.mark.e2e

ELSEWHERE = "127.0.0.2:8765"
# URL-encoded as an attacker would put them in a link. The first two passed the old check
# (starts with "/", not with "//"), and the browser then read them as "//127.0.0.2:8765/...".
OFF_SITE = (
    f"/%5C{ELSEWHERE}/phish",  # "/\host": backslash is a slash to the URL parser
    f"/%09/{ELSEWHERE}/phish",  # "/<tab>/host": tabs are stripped
    f"/%5C%5C{ELSEWHERE}/phish",
    f"//{ELSEWHERE}/phish",
    f"http://{ELSEWHERE}/phish",
    "javascript:alert(1)",
    f"/%0A/{ELSEWHERE}/phish",
)


def log_in(page, server, query: str) -> None:  # type: ignore[no-untyped-def]
    email = "trainee@forceskill.local"
    page.goto(f"{server.url}/login?next={query}")
    page.get_by_label("Email").fill(email)
    page.get_by_label("Password").fill(server.passwords[email])
    page.get_by_role("button", name="Log in").click()
    page.wait_for_url(lambda url: "/login" not in url)
    page.wait_for_load_state()


@pytest.mark.parametrize("next_", OFF_SITE)
def test_finding_11_login_never_redirects_off_site(page, demo_server, next_: str) -> None:  # type: ignore[no-untyped-def]
    dialogs: list[str] = []
    page.on("dialog", lambda d: (dialogs.append(d.message), d.dismiss()))
    log_in(page, demo_server, next_)
    landed = urlsplit(page.url)
    assert f"{landed.scheme}://{landed.netloc}" == demo_server.url
    assert landed.path == "/trials"
    assert dialogs == []


def test_finding_11_login_still_follows_a_path_on_this_site(page, demo_server) -> None:  # type: ignore[no-untyped-def]
    log_in(page, demo_server, "/instruments%3Fx%3D1%26y%3D2%23top")
    landed = urlsplit(page.url)
    assert f"{landed.scheme}://{landed.netloc}" == demo_server.url
    assert (landed.path, landed.query, landed.fragment) == ("/instruments", "x=1&y=2", "top")
