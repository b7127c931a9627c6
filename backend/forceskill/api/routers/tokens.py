"""API tokens: create (shown once), list, revoke (effective at once)."""

from __future__ import annotations

from fastapi import APIRouter, Request

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.accounts import TokenCreate, TokenCreated, TokenRead
from forceskill.services.accounts import users

router = APIRouter(prefix="/tokens", tags=["tokens"])


@router.get("", response_model=list[TokenRead], dependencies=[require_scope("read")])
def list_tokens(principal: CurrentPrincipal, session: DbSession) -> list[TokenRead]:
    """Your tokens; an admin sees everyone's."""
    return [TokenRead.model_validate(t) for t in users.list_tokens(session, principal)]


@router.post(
    "", response_model=TokenCreated, status_code=201, dependencies=[require_scope("write")]
)
def create_token(
    body: TokenCreate, request: Request, principal: CurrentPrincipal, session: DbSession
) -> TokenCreated:
    created = users.create_token(
        session, request.app.state.secret_key, principal, name=body.name, scopes=body.scopes
    )
    return TokenCreated(**TokenRead.model_validate(created.row).model_dump(), token=created.token)


@router.delete("/{token_id}", response_model=TokenRead, dependencies=[require_scope("write")])
def revoke_token(token_id: int, principal: CurrentPrincipal, session: DbSession) -> TokenRead:
    return TokenRead.model_validate(users.revoke_token(session, principal, token_id))
