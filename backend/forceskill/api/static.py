"""The browser pages: Jinja2 templates on one base layout, static assets, plotly.js (offline).

plotly.js (4.85 MB) is read and gzipped once per process, when an app is first made, and served
from memory at a URL naming its content hash, cached for a year as immutable: a new plotly.js is
a new URL. The
pages' own scripts and styles keep their URLs (ES modules import each other by relative path),
so they are served ``no-cache`` with their ETag: a browser revalidates them (a 304) and sees an
upgrade at once.
"""

from __future__ import annotations

import functools
import gzip
import hashlib
import os
from collections.abc import Callable
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import plotly
from fastapi import FastAPI, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates
from starlette.types import Scope

import forceskill

PAGES = (
    "login", "trials", "live", "instruments", "admin", "robot", "trial", "subject", "cohort",
    "rate", "campaigns",
)  # fmt: skip
IMMUTABLE = "public, max-age=31536000, immutable"
REVALIDATE = "no-cache"
UNVERSIONED_PLOTLY = "/vendor/plotly.min.js"
"""The URL earlier pages used: the same file, revalidated on every use instead of kept."""


def frontend_dir() -> Path:
    """The pages: inside the wheel (``_frontend``) or at the checkout's top level."""
    package = Path(forceskill.__file__).resolve().parent
    for candidate in (package / "_frontend", package.parents[1] / "frontend"):
        if (candidate / "templates" / "base.html").exists():
            return candidate
    raise FileNotFoundError("forceskill's frontend folder is missing from this installation")


def plotly_js() -> Path:
    return Path(plotly.__file__).parent / "package_data" / "plotly.min.js"


@dataclass(frozen=True)
class CompressedAsset:
    """A file held in memory as it is and gzipped, with the URL and ETag of its content."""

    url: str
    plain: bytes
    gzipped: bytes
    etag: str
    media_type: str

    @classmethod
    def of(cls, path: Path, prefix: str, media_type: str = "text/javascript") -> CompressedAsset:
        plain = path.read_bytes()
        digest = hashlib.sha256(plain).hexdigest()[:16]
        name = path.name.split(".", 1)
        return cls(
            url=f"{prefix}/{name[0]}-{digest}.{name[1]}",
            plain=plain,
            gzipped=gzip.compress(plain, compresslevel=9, mtime=0),
            etag=f'"{digest}"',
            media_type=media_type,
        )

    def response(self, request: Request, cache_control: str) -> Response:
        """The file, gzipped if the request accepts gzip; a 304 for a matching If-None-Match."""
        headers = {"Cache-Control": cache_control, "Vary": "Accept-Encoding", "ETag": self.etag}
        asked = [
            tag.strip().removeprefix("W/")
            for tag in request.headers.get("if-none-match", "").split(",")
        ]
        if self.etag in asked or asked == ["*"]:
            return Response(status_code=304, headers=headers)
        body = self.plain
        if accepts_gzip(request.headers.get("accept-encoding", "")):
            body = self.gzipped
            headers["Content-Encoding"] = "gzip"
        return Response(body, media_type=self.media_type, headers=headers)


@functools.cache
def plotly_asset() -> CompressedAsset:
    """plotly.js, compressed once per process (0.12 s) however many apps it makes."""
    return CompressedAsset.of(plotly_js(), "/vendor")


def accepts_gzip(accept_encoding: str) -> bool:
    """Whether an Accept-Encoding header allows gzip (named or ``*``, without ``q=0``)."""
    allowed: dict[str, bool] = {}
    for item in accept_encoding.split(","):
        coding, _, params = item.strip().partition(";")
        quality = 1.0
        for param in params.split(";"):
            key, _, value = param.strip().partition("=")
            if key == "q":
                try:
                    quality = float(value)
                except ValueError:
                    quality = 0.0
        allowed[coding.strip().lower()] = quality > 0
    return allowed.get("gzip", allowed.get("x-gzip", allowed.get("*", False)))


class RevalidatedStaticFiles(StaticFiles):
    """Static files a browser keeps but asks about again each time (ETag, Last-Modified)."""

    def file_response(
        self, full_path: PathLike[str] | str, stat_result: os.stat_result, scope: Scope,
        status_code: int = 200,
    ) -> Response:  # fmt: skip
        response = super().file_response(full_path, stat_result, scope, status_code)
        response.headers["Cache-Control"] = REVALIDATE
        return response


def mount_frontend(app: FastAPI) -> None:
    """Serve the pages at / and /<page>, assets at /static, plotly.js gzipped at a versioned
    /vendor URL the templates name (``plotly_src``), offline."""
    root = frontend_dir()
    script = plotly_asset()
    templates = Jinja2Templates(directory=root / "templates")
    templates.env.globals["plotly_src"] = script.url
    app.mount("/static", RevalidatedStaticFiles(directory=root / "static"), name="static")

    @app.get(script.url, include_in_schema=False)
    def _plotly(request: Request) -> Response:
        return script.response(request, IMMUTABLE)

    @app.get(UNVERSIONED_PLOTLY, include_in_schema=False)
    def _plotly_unversioned(request: Request) -> Response:
        return script.response(request, REVALIDATE)

    @app.get("/", include_in_schema=False)
    def _index() -> RedirectResponse:
        return RedirectResponse("/trials")

    for page in PAGES:
        app.add_api_route(
            f"/{page}", _page(templates, page), include_in_schema=False, methods=["GET"]
        )


def _page(templates: Jinja2Templates, page: str) -> Callable[[Request], HTMLResponse]:
    """The route of one page (a closure, so the page name is not a query parameter)."""

    def serve(request: Request) -> HTMLResponse:
        return templates.TemplateResponse(request, f"{page}.html")

    return serve
