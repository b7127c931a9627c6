"""The browser pages: the frontend folder and plotly.js from the installed plotly package."""

from __future__ import annotations

from pathlib import Path

import plotly
from fastapi import FastAPI
from fastapi.responses import FileResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

import forceskill

PAGES = ("login", "trials", "live", "instruments", "admin", "robot", "trial", "subject", "cohort")


def frontend_dir() -> Path:
    """The pages: inside the wheel (``_frontend``) or at the checkout's top level."""
    package = Path(forceskill.__file__).resolve().parent
    for candidate in (package / "_frontend", package.parents[1] / "frontend"):
        if (candidate / "login.html").exists():
            return candidate
    raise FileNotFoundError("forceskill's frontend folder is missing from this installation")


def plotly_js() -> Path:
    return Path(plotly.__file__).parent / "package_data" / "plotly.min.js"


def mount_frontend(app: FastAPI) -> None:
    """Serve the pages at / and /<page>, assets at /static, plotly.js at /vendor (offline)."""
    root = frontend_dir()
    app.mount("/static", StaticFiles(directory=root / "static"), name="static")

    @app.get("/vendor/plotly.min.js", include_in_schema=False)
    def _plotly() -> FileResponse:
        return FileResponse(plotly_js(), media_type="text/javascript")

    @app.get("/", include_in_schema=False)
    def _index() -> RedirectResponse:
        return RedirectResponse("/trials")

    for page in PAGES:
        path = root / f"{page}.html"

        def _serve(path: Path = path) -> FileResponse:
            return FileResponse(path, media_type="text/html")

        app.add_api_route(f"/{page}", _serve, include_in_schema=False, methods=["GET"])
