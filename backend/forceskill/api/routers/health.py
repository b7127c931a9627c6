"""Liveness, database reachability and, in scale-out, the broker's."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Request
from pydantic import BaseModel
from sqlalchemy import text

from forceskill import __version__
from forceskill.api.deps import DbSession, public

router = APIRouter(tags=["health"])

BrokerState = Literal["none", "ok", "unavailable"]
"""``none``: no broker configured (embedded); ``unavailable``: Redis does not answer."""


class Health(BaseModel):
    status: str
    version: str
    database: str
    broker: BrokerState


@router.get("/health", response_model=Health, dependencies=[public()])
def health(request: Request, session: DbSession) -> Health:
    """The process is up (``status`` stays "ok" during a broker outage: logins and job
    submissions answer 503 then, ingest goes on); ``broker`` says whether Redis answers."""
    session.execute(text("SELECT 1"))
    broker = request.app.state.broker
    state: BrokerState = "none" if broker is None else "ok" if broker.reachable() else "unavailable"
    return Health(
        status="ok",
        version=__version__,
        database=session.get_bind().dialect.name,
        broker=state,
    )
