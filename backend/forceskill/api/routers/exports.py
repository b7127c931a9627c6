"""The research export: a zipped Frictionless Data Package of the consented subjects."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.common import PlainText
from forceskill.services.exports import research
from forceskill.services.text_out import attachment

router = APIRouter(prefix="/exports", tags=["exports"])


@router.get(
    "/research",
    response_class=Response,
    dependencies=[require_scope("research")],
    responses={200: {"content": {research.MEDIA_TYPE: {}}, "description": "The package"}},
)
def research_export(
    principal: CurrentPrincipal,
    session: DbSession,
    cohort: Annotated[PlainText | None, Query(min_length=1, max_length=120)] = None,
) -> Response:
    """The subjects you may see who consented to research (of the cohort named, else all),
    de-identified: ``datapackage.json`` and CSV tables in a zip (docs/exports.md). 413 when
    larger than one request builds: `forceskill export research` on the server."""
    content = research.research_zip(session, principal, cohort)
    return Response(
        content,
        media_type=research.MEDIA_TYPE,
        headers={"Content-Disposition": attachment("forceskill-research", "zip")},
    )
