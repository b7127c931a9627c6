"""Experts and their ratings of trials (a score on a stated scale, with a comment)."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import (
    Principal,
    ensure_can_read_subject,
    subject_visibility,
)
from forceskill.services.errors import Conflict, NotFound
from forceskill.services.validation import check_score
from forceskill.storage.models import Expert, Rating, Subject, Trial, UserRole


def list_experts(session: Session, principal: Principal) -> list[Expert]:
    principal.require_scope("read")
    return list(session.scalars(select(Expert).order_by(Expert.code)))


def get_expert(session: Session, principal: Principal, expert_id: int) -> Expert:
    expert = session.get(Expert, expert_id)
    if expert is None:
        raise NotFound(f"no expert with id {expert_id}")
    return expert


def create_expert(session: Session, principal: Principal, *, code: str, name: str) -> Expert:
    principal.require_scope("write")
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    if session.scalar(select(Expert.id).where(Expert.code == code)) is not None:
        raise Conflict(f"an expert with code {code!r} already exists")
    expert = Expert(code=code, name=name)
    session.add(expert)
    session.flush()
    audit.record(session, principal.user, "create", "expert", expert.id, code=code)
    return expert


def update_expert(session: Session, principal: Principal, expert_id: int, *, name: str) -> Expert:
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    expert = get_expert(session, principal, expert_id)
    expert.name = name
    session.flush()
    audit.record(session, principal.user, "update", "expert", expert.id)
    return expert


def list_ratings(
    session: Session,
    principal: Principal,
    *,
    trial_id: int | None = None,
    expert_id: int | None = None,
) -> list[Rating]:
    principal.require_scope("read")
    stmt = (
        select(Rating)
        .join(Trial)
        .join(Subject)
        .where(subject_visibility(principal))
        .order_by(Rating.trial_id, Rating.expert_id)
    )
    if trial_id is not None:
        stmt = stmt.where(Rating.trial_id == trial_id)
    if expert_id is not None:
        stmt = stmt.where(Rating.expert_id == expert_id)
    return list(session.scalars(stmt))


def create_rating(
    session: Session,
    principal: Principal,
    *,
    expert_id: int,
    trial_id: int,
    score: float | None,
    scale_min: float = 0.0,
    scale_max: float = 3.0,
    raw_score: float | None = None,
    raw_scale_max: float | None = None,
    comment: str = "",
) -> Rating:
    """Instructors rate the trials they can see; one rating per expert and trial."""
    principal.require_scope("write")
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    trial = session.get(Trial, trial_id)
    if trial is None:
        raise NotFound(f"no trial with id {trial_id}")
    ensure_can_read_subject(session, principal, trial.subject)
    if session.get(Expert, expert_id) is None:
        raise NotFound(f"no expert with id {expert_id}")
    check_score(score, scale_min, scale_max)
    taken = session.scalar(
        select(Rating.id).where(Rating.expert_id == expert_id, Rating.trial_id == trial_id)
    )
    if taken is not None:
        raise Conflict("this expert has already rated this trial; update that rating instead")
    rating = Rating(
        expert_id=expert_id,
        trial_id=trial_id,
        score=score,
        scale_min=scale_min,
        scale_max=scale_max,
        raw_score=raw_score,
        raw_scale_max=raw_scale_max,
        comment=comment,
    )
    session.add(rating)
    session.flush()
    audit.record(session, principal.user, "create", "rating", rating.id)
    return rating


def update_rating(
    session: Session, principal: Principal, rating_id: int, *, changes: dict[str, object]
) -> Rating:
    principal.require_scope("write")
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    rating = session.get(Rating, rating_id)
    if rating is None:
        raise NotFound(f"no rating with id {rating_id}")
    ensure_can_read_subject(session, principal, rating.trial.subject)
    score = changes.get("score", rating.score)
    check_score(
        float(score) if isinstance(score, int | float) else None,
        float(changes.get("scale_min", rating.scale_min)),  # type: ignore[arg-type]
        float(changes.get("scale_max", rating.scale_max)),  # type: ignore[arg-type]
    )
    for field, value in changes.items():
        setattr(rating, field, value)
    session.flush()
    audit.record(session, principal.user, "update", "rating", rating.id, fields=sorted(changes))
    return rating
