"""Experts, their ratings of trials, the account linked to each expert, and the caller's rating."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Response, status

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.ratings import (
    MAX_ID,
    ExpertCreate,
    ExpertLinkCreate,
    ExpertLinkRead,
    ExpertRead,
    ExpertUpdate,
    MyRatingPut,
    MyRatingRead,
    RatingCreate,
    RatingRead,
    RatingUpdate,
)
from forceskill.services.assessment import expert_links, ratings
from forceskill.storage.models import Expert, ExpertLink, Rating

router = APIRouter(tags=["experts"])
RowId = Annotated[int, Path(ge=1, le=MAX_ID, description="database id")]


@router.get("/experts", response_model=list[ExpertRead], dependencies=[require_scope("read")])
def list_experts(principal: CurrentPrincipal, session: DbSession) -> list[ExpertRead]:
    return [ExpertRead.model_validate(e) for e in ratings.list_experts(session, principal)]


@router.post(
    "/experts", response_model=ExpertRead, status_code=201, dependencies=[require_scope("write")]
)
def create_expert(
    body: ExpertCreate, principal: CurrentPrincipal, session: DbSession
) -> ExpertRead:
    return ExpertRead.model_validate(ratings.create_expert(session, principal, **body.model_dump()))


@router.get("/experts/{expert_id}", response_model=ExpertRead, dependencies=[require_scope("read")])
def read_expert(expert_id: int, principal: CurrentPrincipal, session: DbSession) -> ExpertRead:
    return ExpertRead.model_validate(ratings.get_expert(session, principal, expert_id))


@router.patch(
    "/experts/{expert_id}", response_model=ExpertRead, dependencies=[require_scope("write")]
)
def update_expert(
    expert_id: int, body: ExpertUpdate, principal: CurrentPrincipal, session: DbSession
) -> ExpertRead:
    expert = ratings.update_expert(session, principal, expert_id, name=body.name)
    return ExpertRead.model_validate(expert)


def _link_read(link: ExpertLink) -> ExpertLinkRead:
    return ExpertLinkRead(
        expert_id=link.expert_id,
        expert_code=link.expert.code,
        user_id=link.user_id,
        user_email=link.user.email,
        user_display_name=link.user.display_name,
        linked_at=link.linked_at,
    )


@router.get(
    "/expert-links", response_model=list[ExpertLinkRead], dependencies=[require_scope("admin")]
)
def list_expert_links(principal: CurrentPrincipal, session: DbSession) -> list[ExpertLinkRead]:
    """Which account rates as which expert (admins)."""
    links = expert_links.list_links(session, principal)
    return [_link_read(link) for link in links]


@router.put(
    "/experts/{expert_id}/link",
    response_model=ExpertLinkRead,
    dependencies=[require_scope("admin")],
)
def link_expert(
    expert_id: RowId, body: ExpertLinkCreate, principal: CurrentPrincipal, session: DbSession
) -> ExpertLinkRead:
    """Make an instructor (or admin) account the one that rates as this expert (audited)."""
    expert_links.link_expert(session, principal, expert_id, body.user_id)
    return _link_read(session.get_one(ExpertLink, expert_id))


@router.delete("/experts/{expert_id}/link", status_code=204, dependencies=[require_scope("admin")])
def unlink_expert(expert_id: RowId, principal: CurrentPrincipal, session: DbSession) -> Response:
    """No account rates as this expert any more; its ratings stay (audited)."""
    expert_links.unlink_expert(session, principal, expert_id)
    return Response(status_code=204)


@router.get("/ratings", response_model=list[RatingRead], dependencies=[require_scope("read")])
def list_ratings(
    principal: CurrentPrincipal,
    session: DbSession,
    trial_id: int | None = None,
    expert_id: int | None = None,
) -> list[RatingRead]:
    rows = ratings.list_ratings(session, principal, trial_id=trial_id, expert_id=expert_id)
    return [RatingRead.model_validate(r) for r in rows]


@router.post(
    "/ratings", response_model=RatingRead, status_code=201, dependencies=[require_scope("write")]
)
def create_rating(
    body: RatingCreate, principal: CurrentPrincipal, session: DbSession
) -> RatingRead:
    """A rating on a stated 0-3 scale (data entry): admins as any expert, instructors as theirs."""
    return RatingRead.model_validate(ratings.create_rating(session, principal, **body.model_dump()))


@router.patch(
    "/ratings/{rating_id}", response_model=RatingRead, dependencies=[require_scope("write")]
)
def update_rating(
    rating_id: int, body: RatingUpdate, principal: CurrentPrincipal, session: DbSession
) -> RatingRead:
    """Change a rating's score or comment; the audit row keeps the old and new values."""
    changes = body.model_dump(exclude_unset=True)
    return RatingRead.model_validate(
        ratings.update_rating(session, principal, rating_id, changes=changes)
    )


def _my_rating_read(expert: Expert | None, rating: Rating | None) -> MyRatingRead:
    return MyRatingRead(
        expert=ExpertRead.model_validate(expert) if expert else None,
        rating=RatingRead.model_validate(rating) if rating else None,
        native_score=ratings.native_score(rating, expert) if rating and expert else None,
    )


@router.get(
    "/trials/{trial_id}/my-rating",
    response_model=MyRatingRead,
    dependencies=[require_scope("read")],
)
def read_my_rating(
    trial_id: RowId, principal: CurrentPrincipal, session: DbSession
) -> MyRatingRead:
    """The expert the caller rates as (null if unlinked) and that expert's rating of the trial."""
    return _my_rating_read(*ratings.my_rating(session, principal, trial_id))


@router.put(
    "/trials/{trial_id}/my-rating",
    response_model=MyRatingRead,
    dependencies=[require_scope("write")],
    responses={201: {"model": MyRatingRead, "description": "the rating was created"}},
)
def put_my_rating(
    trial_id: RowId,
    body: MyRatingPut,
    principal: CurrentPrincipal,
    session: DbSession,
    response: Response,
) -> MyRatingRead:
    """Rate the trial as the caller's linked expert on that expert's scale, or change that
    rating (201 when created, 200 when changed; the change is audited with old and new)."""
    rating, created = ratings.rate_trial(
        session, principal, trial_id, score=body.score, comment=body.comment
    )
    if created:
        response.status_code = status.HTTP_201_CREATED
    return _my_rating_read(rating.expert, rating)
