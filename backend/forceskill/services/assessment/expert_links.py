"""Which account rates as which expert: an admin links an instructor (or admin) to one expert.

One account per expert and one expert per account (``ExpertLink``); a trainee is never linked.
Instructors rate only as their linked expert; admins may also enter ratings for any expert.
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal
from forceskill.services.errors import Conflict, Forbidden, InvalidInput, NotFound
from forceskill.storage.models import Expert, ExpertLink, User, UserRole


def link_of(session: Session, user: User) -> ExpertLink | None:
    """The link of this account, if it rates as an expert."""
    return session.scalar(select(ExpertLink).where(ExpertLink.user_id == user.id))


def require_linked(session: Session, user: User) -> Expert:
    """The expert this account rates as, or 403 saying that an admin links accounts."""
    link = link_of(session, user)
    if link is None:
        raise Forbidden(
            "this account is not linked to an expert; an admin links it on the admin page"
        )
    return link.expert


def require_rates_as(session: Session, principal: Principal, expert: Expert) -> None:
    """Admins rate as any expert; instructors only as the expert their account is linked to."""
    if principal.role is UserRole.ADMIN:
        return
    link = link_of(session, principal.user)
    if link is None or link.expert_id != expert.id:
        raise Forbidden(f"this account does not rate as expert {expert.code}")


def link_expert(session: Session, principal: Principal, expert_id: int, user_id: int) -> Expert:
    """Make `user_id` the account that rates as `expert_id` (replacing its previous account)."""
    principal.require_role(UserRole.ADMIN)
    expert = session.get(Expert, expert_id)
    if expert is None:
        raise NotFound(f"no expert with id {expert_id}")
    user = session.get(User, user_id)
    if user is None:
        raise InvalidInput(f"no user with id {user_id}")
    if user.role is UserRole.TRAINEE or not user.is_active:
        raise InvalidInput("only active instructor or admin accounts can rate as an expert")
    taken = link_of(session, user)
    if taken is not None and taken.expert_id != expert.id:
        raise Conflict(
            f"{user.email} already rates as expert {taken.expert.code}; unlink that first"
        )
    current = session.get(ExpertLink, expert.id)
    previous = current.user_id if current else None
    if current is None:
        session.add(ExpertLink(expert_id=expert.id, user_id=user.id))
    else:
        current.user_id = user.id
    session.flush()
    audit.record(session, principal.user, "link", "expert", expert.id,
                 old={"user_id": previous}, new={"user_id": user.id})  # fmt: skip
    return expert


def unlink_expert(session: Session, principal: Principal, expert_id: int) -> Expert:
    """No account rates as `expert_id` any more (its ratings stay)."""
    principal.require_role(UserRole.ADMIN)
    expert = session.get(Expert, expert_id)
    if expert is None:
        raise NotFound(f"no expert with id {expert_id}")
    current = session.get(ExpertLink, expert.id)
    if current is None:  # the expert exists: nothing to unlink is a state, not a missing row
        raise Conflict(f"no account is linked to expert {expert.code}")
    previous = current.user_id
    session.delete(current)
    session.flush()
    audit.record(session, principal.user, "unlink", "expert", expert.id,
                 old={"user_id": previous}, new={"user_id": None})  # fmt: skip
    return expert


def list_links(session: Session, principal: Principal) -> list[ExpertLink]:
    """Every link, by expert code (admins)."""
    principal.require_role(UserRole.ADMIN)
    return list(session.scalars(select(ExpertLink).join(Expert).order_by(Expert.code)))
