"""Schemas of users, logins and API tokens."""

from __future__ import annotations

from datetime import datetime

from pydantic import Field

from forceskill.api.schemas.common import Boolean, ORMModel, PartialUpdate, StrictInput
from forceskill.services.accounts.access import SCOPES
from forceskill.storage.models import UserRole


class LoginRequest(StrictInput):
    email: str = Field(min_length=3, max_length=254)
    password: str = Field(min_length=1, max_length=1024)


class PasswordChange(StrictInput):
    current_password: str = Field(min_length=1, max_length=1024)
    new_password: str = Field(min_length=12, max_length=1024)


class UserRead(ORMModel):
    id: int
    email: str
    display_name: str
    role: UserRole
    is_active: bool
    created_at: datetime


class MeRead(UserRead):
    subject_id: int | None = None
    csrf_token: str | None = None


class UserCreate(StrictInput):
    email: str = Field(min_length=3, max_length=254, pattern=r"^[^@\s]+@[^@\s]+$")
    display_name: str = Field(min_length=1, max_length=120)
    role: UserRole
    password: str = Field(min_length=12, max_length=1024)


class UserUpdate(PartialUpdate):
    display_name: str | None = Field(default=None, min_length=1, max_length=120)
    role: UserRole | None = None
    is_active: Boolean | None = None
    password: str | None = Field(default=None, min_length=12, max_length=1024)


class TokenCreate(StrictInput):
    name: str = Field(min_length=1, max_length=120)
    scopes: list[str] = Field(min_length=1, max_length=len(SCOPES))


class TokenRead(ORMModel):
    id: int
    user_id: int
    name: str
    prefix: str
    scopes: list[str]
    created_at: datetime
    last_used_at: datetime | None
    revoked_at: datetime | None


class TokenCreated(TokenRead):
    token: str = Field(description="The secret token. It is shown this once only.")
