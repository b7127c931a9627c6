"""/docs and /redoc list the API's operations with every request outside the server refused
(the network off) and no console error: their bundles are packaged, their CSP allows them."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.timeout(180)


def _offline(page, demo_server) -> list[str]:  # type: ignore[no-untyped-def]
    """Refuse every request that does not go to the demo server; return the refused URLs."""
    refused: list[str] = []

    def route(route) -> None:  # type: ignore[no-untyped-def]
        if route.request.url.startswith(demo_server.url):
            route.continue_()
        else:
            refused.append(route.request.url)
            route.abort()

    page.context.route("**/*", route)
    return refused


def test_swagger_ui_lists_the_operations_offline(page, demo_server) -> None:
    refused = _offline(page, demo_server)
    page.goto(f"{demo_server.url}/docs")
    page.wait_for_function(
        "() => document.querySelectorAll('.opblock').length > 20", timeout=60_000
    )
    assert page.locator(".opblock-summary-path", has_text="/api/v1/health").count() >= 1
    assert refused == []


def test_redoc_lists_the_operations_offline(page, demo_server) -> None:
    refused = _offline(page, demo_server)
    # ReDoc's bundle hard-codes its vendor's logo from cdn.redoc.ly: the page's CSP refuses it
    # (so nothing leaves the machine) and ReDoc hides the image; that refusal is the one error
    page.expected_errors = ["https://cdn.redoc.ly/redoc/logo-mini.svg"]
    page.goto(f"{demo_server.url}/redoc")
    page.wait_for_function(
        "() => document.querySelectorAll('[data-section-id^=\"operation/\"]').length > 20",
        timeout=60_000,
    )
    assert page.get_by_text("/api/v1/health").count() >= 1
    assert refused == []
