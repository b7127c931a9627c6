"""The browser pages: Jinja2 templates on one base layout, static assets, plotly.js (offline)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import plotly
from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates

import forceskill

PAGES = ("login", "trials", "live", "instruments", "admin", "robot", "trial", "subject", "cohort")


def frontend_dir() -> Path:
    """The pages: inside the wheel (``_frontend``) or at the checkout's top level."""
    package = Path(forceskill.__file__).resolve().parent
    for candidate in (package / "_frontend", package.parents[1] / "frontend"):
        if (candidate / "templates" / "base.html").exists():
            return candidate
    raise FileNotFoundError("forceskill's frontend folder is missing from this installation")


def plotly_js() -> Path:
    return Path(plotly.__file__).parent / "package_data" / "plotly.min.js"


def mount_frontend(app: FastAPI) -> None:
    """Serve the pages at / and /<page>, assets at /static, plotly.js at /vendor (offline)."""
    root = frontend_dir()
    templates = Jinja2Templates(directory=root / "templates")
    app.mount("/static", StaticFiles(directory=root / "static"), name="static")

    @app.get("/vendor/plotly.min.js", include_in_schema=False)
    def _plotly() -> FileResponse:
        return FileResponse(plotly_js(), media_type="text/javascript")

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
