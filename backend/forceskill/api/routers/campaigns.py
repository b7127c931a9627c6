"""Rating campaigns: instructors and admins make and follow them (``read``/``write``); raters
reach only their queues (``rate``, the one scope a ``rater`` account holds)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Path, Request, Response
from fastapi.responses import JSONResponse, PlainTextResponse, StreamingResponse
from sqlalchemy.orm import Session

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.error_responses import declare
from forceskill.api.heavy import heavy_read
from forceskill.api.routers.jobs import accepted
from forceskill.api.routers.media import stream, unsatisfiable
from forceskill.api.schemas.campaigns import (
    MAX_ID,
    CampaignCreate,
    CampaignRead,
    CampaignStateSet,
    CampaignSummaryRead,
    CampaignToReference,
    ForceViewRead,
    FormCreate,
    FormRead,
    QueueEntryRead,
    QueueItemRead,
    RaterRead,
    RatingSave,
    ReliabilityRead,
    SavedRatingRead,
)
from forceskill.api.schemas.jobs import JobRead
from forceskill.services.accounts.access import Principal
from forceskill.services.campaigns import (
    campaigns,
    closing,
    export,
    forms,
    queue,
    ratings,
    reliability,
    to_reference,
)
from forceskill.services.media.serving import RangeNotSatisfiable

router = APIRouter(prefix="/campaigns", tags=["campaigns"])
CampaignId = Annotated[int, Path(ge=1, le=MAX_ID, description="campaign id")]
ItemId = Annotated[int, Path(ge=1, le=MAX_ID, description="item id (the same for every rater)")]
RATE = [require_scope("rate")]


@router.get("/forms", response_model=list[FormRead], dependencies=[require_scope("read")])
def list_forms(principal: CurrentPrincipal, session: DbSession) -> list[FormRead]:
    """The built-in forms and the newest version of each site form."""
    return [FormRead(**f.to_dict()) for f in forms.list_forms(session, principal)]


@router.post(
    "/forms", status_code=201, response_model=FormRead, dependencies=[require_scope("write")]
)
def create_form(body: FormCreate, principal: CurrentPrincipal, session: DbSession) -> FormRead:
    """A site form, or the next version of one; campaigns already made keep their version."""
    form = forms.create_form(
        session,
        principal,
        key=body.key,
        name=body.name,
        description=body.description,
        items=[i.model_dump() for i in body.items],
    )
    return FormRead(**form.to_dict())


@router.get("/raters", response_model=list[RaterRead], dependencies=[require_scope("write")])
def list_raters(principal: CurrentPrincipal, session: DbSession) -> list[RaterRead]:
    """Accounts a campaign may name as raters (instructors and raters): id, name and role."""
    users = campaigns.list_raters(session, principal)
    return [RaterRead(id=u.id, display_name=u.display_name, role=u.role.value) for u in users]


@router.post(
    "", status_code=201, response_model=CampaignRead, dependencies=[require_scope("write")]
)
def create_campaign(
    body: CampaignCreate, principal: CurrentPrincipal, session: DbSession
) -> CampaignRead:
    """A new open campaign: aliases, a balanced assignment and each rater's order from a seed."""
    campaign = campaigns.create_campaign(
        session,
        principal,
        name=body.name,
        form_key=body.form,
        form_version=body.form_version,
        trial_ids=body.trial_ids,
        rater_ids=body.rater_ids,
        ratings_per_trial=body.ratings_per_trial,
        deadline=body.deadline,
        seed=body.seed,
    )
    return CampaignRead(**campaigns.describe(session, principal, campaign))


@router.get("", response_model=list[CampaignSummaryRead], dependencies=RATE)
def list_campaigns(principal: CurrentPrincipal, session: DbSession) -> list[CampaignSummaryRead]:
    """The campaigns the caller manages or rates in, newest first (at most 500)."""
    result = []
    for campaign in campaigns.list_campaigns(session, principal):
        data = campaigns.describe(session, principal, campaign)
        form = data["form"]
        result.append(
            CampaignSummaryRead(
                id=data["id"],
                name=data["name"],
                state=data["state"],
                deadline=data["deadline"],
                form=f"{form['name']} (v{form['version']})",
                n_items=data["n_items"],
                my_progress=data["my_progress"],
                manages=data["manager"] is not None,
            )
        )
    return result


@router.get("/{campaign_id}", response_model=CampaignRead, dependencies=RATE)
def read_campaign(
    campaign_id: CampaignId, principal: CurrentPrincipal, session: DbSession
) -> CampaignRead:
    """State, progress and the form with its items; managers also read trials and raters."""
    campaign = campaigns.get_campaign(session, principal, campaign_id)
    return CampaignRead(**campaigns.describe(session, principal, campaign))


@router.put(
    "/{campaign_id}/state", response_model=CampaignRead, dependencies=[require_scope("write")]
)
def set_state(
    campaign_id: CampaignId, body: CampaignStateSet, principal: CurrentPrincipal, session: DbSession
) -> CampaignRead:
    """Close (or reopen) a campaign; a closed campaign saves no rating, and closing judges the
    trials waiting for its consensus under a progression criterion (their campaign part fails)."""
    campaign = closing.set_campaign_state(session, principal, campaign_id, state=body.state)
    return CampaignRead(**campaigns.describe(session, principal, campaign))


@router.get(
    "/{campaign_id}/next",
    response_model=QueueItemRead,
    responses={204: {"description": "every assigned item has a final rating"}},
    dependencies=RATE,
)
def next_item(
    campaign_id: CampaignId, principal: CurrentPrincipal, session: DbSession
) -> QueueItemRead | Response:
    """The caller's next item without a final rating, in their own shuffled order."""
    item = queue.next_item(session, principal, campaign_id)
    return Response(status_code=204) if item is None else QueueItemRead(**item)


@router.get("/{campaign_id}/queue", response_model=list[QueueEntryRead], dependencies=RATE)
def read_queue(
    campaign_id: CampaignId, principal: CurrentPrincipal, session: DbSession
) -> list[QueueEntryRead]:
    """The caller's items in their own order, with which are final (to review or amend)."""
    return [QueueEntryRead(**e) for e in queue.my_queue(session, principal, campaign_id)]


@router.get("/{campaign_id}/items/{item_id}", response_model=QueueItemRead, dependencies=RATE)
def read_item(
    campaign_id: CampaignId, item_id: ItemId, principal: CurrentPrincipal, session: DbSession
) -> QueueItemRead:
    """An item assigned to the caller, with their own rating and its history."""
    return QueueItemRead(**queue.get_item(session, principal, campaign_id, item_id))


@router.get("/{campaign_id}/items/{item_id}/force", response_model=ForceViewRead, dependencies=RATE)
def read_force(
    campaign_id: CampaignId, item_id: ItemId, principal: CurrentPrincipal, session: DbSession
) -> ForceViewRead:
    """The item's force profiles (campaign-scoped: the URL and figure name no trial)."""
    return ForceViewRead(**queue.force_view(session, principal, campaign_id, item_id))


@router.get(
    "/{campaign_id}/items/{item_id}/video",
    response_class=StreamingResponse,
    dependencies=RATE,
    responses={**declare(416), 206: {"description": "The range asked for"}},
)
def read_video(
    campaign_id: CampaignId,
    item_id: ItemId,
    request: Request,
    principal: CurrentPrincipal,
    session: DbSession,
    range_: Annotated[str | None, Header(alias="Range")] = None,
) -> Response:
    """The item's video (campaign-scoped: the URL names no trial); ``Range: bytes=a-b`` gets
    206 with ``Content-Range``."""
    try:
        served = queue.item_video(session, principal, campaign_id, item_id, range_)
    except RangeNotSatisfiable as exc:
        return unsatisfiable(exc)
    return stream(request, served)


@router.post("/{campaign_id}/ratings", response_model=SavedRatingRead, dependencies=RATE)
def save_rating(
    campaign_id: CampaignId, body: RatingSave, principal: CurrentPrincipal, session: DbSession
) -> SavedRatingRead:
    """Save a draft, a final rating, or amend a final one with a reason (history kept)."""
    saved = ratings.save_rating(
        session,
        principal,
        campaign_id,
        item_id=body.item,
        scores=dict(body.scores),
        final=body.final,
        comment=body.comment,
        reason=body.reason,
    )
    return SavedRatingRead(**saved)


@router.get(
    "/{campaign_id}/reliability",
    response_model=ReliabilityRead,
    dependencies=[require_scope("read")],
    responses=declare(503),
)
def read_reliability(
    campaign_id: CampaignId, request: Request, principal: CurrentPrincipal, session: DbSession
) -> Response:
    """ICC, alpha, rater bias and the model against the consensus, from the final ratings now
    (a heavy read: its bootstraps take seconds on large campaigns)."""
    return heavy_read(request, session, principal, compute_reliability, campaign_id=campaign_id)


def compute_reliability(
    session: Session, principal: Principal, *, campaign_id: int
) -> ReliabilityRead:
    """The reliability report (run by `api.heavy`, in a worker where the data allows)."""
    return ReliabilityRead(**reliability.reliability(session, principal, campaign_id))


@router.get(
    "/{campaign_id}/export",
    response_class=PlainTextResponse,
    responses={200: {"content": {"text/csv": {}}}},
    dependencies=[require_scope("read")],
)
def export_ratings(
    campaign_id: CampaignId, principal: CurrentPrincipal, session: DbSession
) -> PlainTextResponse:
    """The final ratings in long form (one row per rating and form item), formula-safe."""
    name, text = export.export_csv(session, principal, campaign_id)
    disposition = f'attachment; filename="{name}"'  # the name holds only the campaign id
    return PlainTextResponse(
        text, media_type="text/csv", headers={"Content-Disposition": disposition}
    )


@router.post(
    "/{campaign_id}/reference",
    status_code=202,
    response_model=JobRead,
    responses={202: {"description": "the build job (its result links the version)"}},
    dependencies=[require_scope("admin")],
)
def build_reference(
    campaign_id: CampaignId, body: CampaignToReference, principal: CurrentPrincipal,
    session: DbSession,
) -> JSONResponse:  # fmt: skip
    """Queue a new site reference version learnt from a closed campaign's final ratings."""
    return accepted(to_reference.request_reference(session, principal, campaign_id, name=body.name))
