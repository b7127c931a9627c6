"""Experts and their ratings of trials."""

from __future__ import annotations

from fastapi import APIRouter

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.catalog import (
    ExpertCreate,
    ExpertRead,
    ExpertUpdate,
    RatingCreate,
    RatingRead,
    RatingUpdate,
)
from forceskill.services.assessment import ratings

router = APIRouter(tags=["experts"])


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
    return RatingRead.model_validate(ratings.create_rating(session, principal, **body.model_dump()))


@router.patch(
    "/ratings/{rating_id}", response_model=RatingRead, dependencies=[require_scope("write")]
)
def update_rating(
    rating_id: int, body: RatingUpdate, principal: CurrentPrincipal, session: DbSession
) -> RatingRead:
    changes = body.model_dump(exclude_unset=True)
    return RatingRead.model_validate(
        ratings.update_rating(session, principal, rating_id, changes=changes)
    )
