"""The API's documentation pages, /docs (Swagger UI) and /redoc (ReDoc), working offline.

FastAPI's own pages load their bundles from a CDN, so with the network off (a hospital's
training room) they stay blank. Here the bundles come from the installed ``fastapi_offline``
package: read and gzipped once when the app is made, served at URLs naming their content hash
and cached as immutable, like plotly.js. The pages' inline blocks are allowed by hash
(:mod:`forceskill.api.security_headers`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from importlib.resources import files
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse, Response

from forceskill.api.static import IMMUTABLE, CompressedAsset

DOCS_PATHS = ("/docs", "/redoc")
_BUNDLES = {
    "swagger-ui-bundle.js": "text/javascript",
    "swagger-ui.css": "text/css",
    "redoc.standalone.js": "text/javascript",
    "favicon.png": "image/png",
}


@functools.cache
def _bundles() -> dict[str, CompressedAsset]:
    """The bundles, read and gzipped once per process (every app of it shares them)."""
    folder = Path(str(files("fastapi_offline") / "static"))
    return {
        name: CompressedAsset.of(folder / name, "/api-docs", media)
        for name, media in _BUNDLES.items()
    }


def _serve(asset: CompressedAsset) -> Callable[[Request], Response]:
    def bundle(request: Request) -> Response:
        return asset.response(request, IMMUTABLE)

    return bundle


def mount_api_docs(app: FastAPI) -> None:
    """Serve /docs and /redoc from the packaged bundles (``app.openapi_url`` is their spec)."""
    bundles = _bundles()
    title = f"{app.title} API"
    spec = app.openapi_url or "/openapi.json"

    for asset in bundles.values():
        app.add_api_route(asset.url, _serve(asset), methods=["GET"], include_in_schema=False)

    @app.get("/docs", include_in_schema=False)
    def _swagger(_: Request) -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=spec,
            title=title,
            swagger_js_url=bundles["swagger-ui-bundle.js"].url,
            swagger_css_url=bundles["swagger-ui.css"].url,
            swagger_favicon_url=bundles["favicon.png"].url,
        )

    @app.get("/redoc", include_in_schema=False)
    def _redoc(_: Request) -> HTMLResponse:
        return get_redoc_html(
            openapi_url=spec,
            title=title,
            redoc_js_url=bundles["redoc.standalone.js"].url,
            redoc_favicon_url=bundles["favicon.png"].url,
            with_google_fonts=False,
        )
