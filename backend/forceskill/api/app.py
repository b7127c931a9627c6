"""The FastAPI application factory: REST API under /api/v1, OpenAPI at /docs, the pages at /."""

from __future__ import annotations

import contextlib
import functools
from collections.abc import AsyncIterator, Iterator, Sequence

from fastapi import APIRouter, FastAPI
from fastapi.routing import APIRoute
from starlette.routing import BaseRoute

from forceskill import __version__
from forceskill.api.api_docs import DOCS_PATHS, mount_api_docs
from forceskill.api.body_limit import BodyLimit
from forceskill.api.deps import declared_scope
from forceskill.api.error_responses import document_error_responses
from forceskill.api.errors import install_error_handlers
from forceskill.api.heavy import HeavyReads
from forceskill.api.json_body import JsonBodyGuard
from forceskill.api.methods import MethodGate
from forceskill.api.ratelimit import login_limiter
from forceskill.api.routers import (
    analysis,
    audit,
    auth,
    campaigns,
    cohorts,
    consent,
    exchange,
    experts,
    exports,
    figures,
    governance,
    health,
    ingest,
    instruments,
    jobs,
    live,
    media,
    progression,
    references,
    robot,
    subjects,
    tokens,
    trials,
    uploads,
    users,
    xapi,
)
from forceskill.api.security_headers import install_security_headers
from forceskill.api.static import mount_frontend
from forceskill.api.tus import TusEnvelope, tus_patch
from forceskill.services.accounts.token_use import TokenUseRecorder
from forceskill.services.broker import broker_for
from forceskill.services.ingest.live import LiveHub, favour_live_threads
from forceskill.services.media.store import store_for
from forceskill.services.xapi import config as xapi_config
from forceskill.settings import Settings
from forceskill.storage.engine import make_engine, make_session_factory

API_PREFIX = "/api/v1"


@functools.cache
def api_router() -> APIRouter:
    """Every REST router under /api/v1. A router's lifespan is entered in this order and left in
    the reverse, so `jobs` (the job worker) comes first: it stops last, after ingest has closed
    and the fits of trials completed while stopping have run. Built once per process: every
    app made in it serves these same routes (they hold no app state), so the ~170 routes'
    dependency and response models are analysed once, not again for each app: an app through
    its first requests took 0.75 s with routes of its own, 0.05 s with these (a test makes an
    app each; `benchmarks/suite_parts.py --parts app`)."""
    router = APIRouter(prefix=API_PREFIX)
    for module in (
        jobs,
        health, auth, users, tokens, cohorts, subjects, trials, experts, instruments, exchange,
        ingest, live,
        analysis, audit, figures, robot, references, progression, campaigns, xapi, consent,
        governance, uploads, media, exports,
    ):  # fmt: skip
        router.include_router(module.router)
    return router


def api_routes(routes: Sequence[BaseRoute]) -> Iterator[APIRoute]:
    """Every HTTP route, including those of included routers (kept nested by newer FastAPI)."""
    for route in routes:
        if isinstance(route, APIRoute):
            yield route
        included = getattr(route, "original_router", None)
        if included is not None:
            yield from api_routes(included.routes)


def document_scopes(app: FastAPI) -> None:
    """Copy each route's declared scope into its OpenAPI operation as ``x-required-scope``."""
    for route in api_routes(app.routes):
        if (scope := declared_scope(route)) is not None:
            route.openapi_extra = {**(route.openapi_extra or {}), "x-required-scope": scope}


@contextlib.asynccontextmanager
async def _serving(app: FastAPI) -> AsyncIterator[None]:
    """Run the broker's live threads and the heavy-read worker processes while the app serves,
    and inside them the routers' lifespans (so after ingest stops, both are closed)."""
    broker = app.state.broker
    if broker is not None:
        broker.start()
    app.state.heavy_reads.warm(app.state.session_factory)
    try:
        async with api_router().lifespan_context(app):
            yield
    finally:
        if broker is not None:
            broker.close()
        app.state.heavy_reads.close()


def app_from_environment() -> FastAPI:
    """The app on the environment's settings: what each `serve --workers` process imports."""
    favour_live_threads()
    return create_app(Settings())


def create_app(settings: Settings) -> FastAPI:
    """Build the app on `settings`; the database must already be migrated."""
    app = FastAPI(
        title="forceskill",
        version=__version__,
        description="Surgical cutting skill from scalpel force: trials, fits, features, reports.",
        docs_url=None,  # /docs and /redoc come from api_docs: offline, bundles packaged
        redoc_url=None,
        openapi_url="/openapi.json",
        routes=list(api_router().routes),  # the process's routes, not copies (`api_router`)
        lifespan=_serving,
    )
    engine = make_engine(settings.database_url)
    app.state.settings = settings
    xapi_config.install(xapi_config.from_settings(settings))
    app.state.engine = engine
    app.state.session_factory = make_session_factory(engine)
    app.state.secret_key = settings.resolved_secret_key()
    app.state.broker = broker = broker_for(settings)
    app.state.live_hub = broker.hub if broker is not None else LiveHub()
    app.state.login_limiter = login_limiter(settings, broker)
    app.state.token_use = TokenUseRecorder()
    app.state.media_store = store_for(settings)
    app.state.heavy_reads = HeavyReads(settings.heavy_reads, settings.heavy_read_queue)
    app.add_middleware(JsonBodyGuard)  # inside BodyLimit: it reads a body already bounded
    app.add_middleware(BodyLimit, max_bytes=settings.max_upload_bytes, streamed=tus_patch)
    app.add_middleware(TusEnvelope)
    app.add_middleware(MethodGate)
    install_error_handlers(app)
    install_security_headers(app, DOCS_PATHS)
    document_scopes(app)
    document_error_responses(app)
    mount_api_docs(app)
    mount_frontend(app)
    return app
