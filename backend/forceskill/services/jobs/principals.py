"""The caller a job acts for: stored in its params at submit, rebuilt by the worker, so a job
sees and changes exactly what its submitter could."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from forceskill.services.accounts.access import Principal
from forceskill.services.errors import Forbidden
from forceskill.storage.models import User


def principal_params(principal: Principal) -> dict[str, Any]:
    """The JSON form of `principal` kept in a job's params."""
    return {"user_id": principal.user.id, "scopes": sorted(principal.scopes), "via": principal.via}


def principal_from(session: Session, params: dict[str, Any]) -> Principal:
    """The principal of `principal_params`, refused if its account is gone or deactivated."""
    user = session.get(User, int(params["user_id"]))
    if user is None or not user.is_active:
        raise Forbidden("the account that started this job is no longer active")
    return Principal(user=user, scopes=frozenset(params["scopes"]), via=params["via"])
