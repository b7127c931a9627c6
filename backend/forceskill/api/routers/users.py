"""User administration (admins only)."""

from __future__ import annotations

from fastapi import APIRouter

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.accounts import UserCreate, UserRead, UserUpdate
from forceskill.services.accounts import users
from forceskill.storage.models import UserRole

router = APIRouter(prefix="/users", tags=["users"])


@router.get("", response_model=list[UserRead], dependencies=[require_scope("admin")])
def list_users(principal: CurrentPrincipal, session: DbSession) -> list[UserRead]:
    principal.require_role(UserRole.ADMIN)
    return [UserRead.model_validate(u) for u in users.list_users(session)]


@router.post("", response_model=UserRead, status_code=201, dependencies=[require_scope("admin")])
def create_user(body: UserCreate, principal: CurrentPrincipal, session: DbSession) -> UserRead:
    principal.require_role(UserRole.ADMIN)
    user = users.create_user(session, principal.user, **body.model_dump())
    return UserRead.model_validate(user)


@router.patch("/{user_id}", response_model=UserRead, dependencies=[require_scope("admin")])
def update_user(
    user_id: int, body: UserUpdate, principal: CurrentPrincipal, session: DbSession
) -> UserRead:
    principal.require_role(UserRole.ADMIN)
    user = users.update_user(
        session, principal.user, user_id, keep=principal, **body.model_dump(exclude_unset=True)
    )
    return UserRead.model_validate(user)
