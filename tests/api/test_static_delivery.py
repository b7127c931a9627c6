"""Issue 22 (weight): plotly.js is gzipped once, served at a URL naming its content, cached for a
year; the pages' own scripts and styles are revalidated so an upgrade is seen at once."""

from __future__ import annotations

import gzip
import hashlib
import re

import pytest

import forceskill.api.static as static
from forceskill.api.app import create_app
from forceskill.api.static import PAGES, accepts_gzip, frontend_dir, plotly_js

PLOTLY_SRC = re.compile(
    r'<script defer id="plotly-js" src="([^"]+)"></script>'
    r'|<link rel="preload" as="script" id="plotly-js" href="([^"]+)">'
)
PLOTTING_PAGES = [
    page for page in PAGES if "plotly-js" in (frontend_dir() / f"templates/{page}.html").read_text()
]


def versioned_url() -> str:
    return f"/vendor/plotly-{hashlib.sha256(plotly_js().read_bytes()).hexdigest()[:16]}.min.js"


def test_seven_pages_draw_with_plotly() -> None:
    expected = ["cohort", "instruments", "live", "rate", "robot", "subject", "trial"]
    assert sorted(PLOTTING_PAGES) == expected


@pytest.mark.parametrize("page", PLOTTING_PAGES)
def test_pages_name_plotly_by_its_content_hash(client, page: str) -> None:
    html = client.get(f"/{page}").text
    assert ["".join(found) for found in PLOTLY_SRC.findall(html)] == [versioned_url()]
    assert "/vendor/plotly.min.js" not in html


def test_plotly_is_gzipped_immutable_and_decodes_to_the_file(client) -> None:
    with client.stream("GET", versioned_url(), headers={"Accept-Encoding": "gzip"}) as response:
        raw = b"".join(response.iter_raw())
    assert response.status_code == 200
    assert response.headers["content-encoding"] == "gzip"
    assert response.headers["cache-control"] == "public, max-age=31536000, immutable"
    assert "accept-encoding" in response.headers["vary"].lower()
    assert response.headers["content-type"].startswith("text/javascript")
    assert int(response.headers["content-length"]) == len(raw)
    plain = plotly_js().read_bytes()
    assert len(raw) < 0.4 * len(plain)
    assert gzip.decompress(raw) == plain


@pytest.mark.parametrize("accept", ["identity", "gzip;q=0", "br", ""])
def test_plotly_is_sent_plain_to_a_client_refusing_gzip(client, accept: str) -> None:
    with client.stream("GET", versioned_url(), headers={"Accept-Encoding": accept}) as response:
        raw = b"".join(response.iter_raw())
    assert response.status_code == 200
    assert "content-encoding" not in response.headers
    assert "accept-encoding" in response.headers["vary"].lower()
    assert raw == plotly_js().read_bytes()


@pytest.mark.parametrize(
    ("header", "gzipped"),
    [("gzip", True), ("deflate, gzip;q=0.5", True), ("*", True), ("x-gzip", True),
     ("GZIP ; q=1", True), ("gzip;q=0", False), ("*;q=0", False), ("*, gzip;q=0", False),
     ("gzip;q=nonsense", False), ("identity", False), ("", False)],
)  # fmt: skip
def test_accept_encoding_is_read_with_its_qualities(header: str, gzipped: bool) -> None:
    assert accepts_gzip(header) is gzipped


@pytest.mark.parametrize("asked", ["{etag}", "W/{etag}", '"other", {etag}', "*"])
def test_plotly_answers_a_matching_etag_with_304(client, asked: str) -> None:
    etag = client.get(versioned_url()).headers["etag"]
    again = client.get(versioned_url(), headers={"If-None-Match": asked.format(etag=etag)})
    assert again.status_code == 304 and again.content == b""
    assert again.headers["cache-control"] == "public, max-age=31536000, immutable"


def test_plotly_answers_another_etag_with_the_file(client) -> None:
    response = client.get(versioned_url(), headers={"If-None-Match": '"0123456789abcdef"'})
    assert response.status_code == 200 and response.content == plotly_js().read_bytes()


def test_the_old_plotly_url_is_the_same_file_revalidated(client) -> None:
    response = client.get("/vendor/plotly.min.js")
    assert response.status_code == 200
    assert response.content == plotly_js().read_bytes()  # httpx decodes the gzip
    assert response.headers["cache-control"] == "no-cache"
    assert response.headers["etag"] == client.get(versioned_url()).headers["etag"]


def test_a_wrong_plotly_hash_is_not_found(client) -> None:
    assert client.get("/vendor/plotly-0000000000000000.min.js").status_code == 404


def test_plotly_is_compressed_once_per_process(settings, monkeypatch) -> None:
    from fastapi.testclient import TestClient

    plotly = static.plotly_js().read_bytes()
    calls = []
    real = gzip.compress
    # counts the compressions of plotly.js (the API docs' bundles are compressed once too)
    monkeypatch.setattr(
        static.gzip,
        "compress",
        lambda data, *a, **k: calls.append(data == plotly) or real(data, *a, **k),
    )
    static.plotly_asset.cache_clear()
    for _ in range(2):  # two apps in one process, three requests each
        with TestClient(create_app(settings)) as client:
            for _ in range(3):
                assert client.get(versioned_url()).status_code == 200
    assert calls.count(True) == 1


@pytest.mark.parametrize("path", ["/static/js/dom.js", "/static/css/app.css"])
def test_own_assets_are_revalidated_with_their_etag(client, path: str) -> None:
    first = client.get(path)
    assert first.status_code == 200
    assert first.headers["cache-control"] == "no-cache"
    again = client.get(path, headers={"If-None-Match": first.headers["etag"]})
    assert again.status_code == 304
    assert again.headers["cache-control"] == "no-cache"
