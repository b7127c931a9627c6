"""Experts and their ratings of trials (a score on a stated scale, with a comment).

An expert scores on their own whole-point scale 0..``Expert.scale_max`` (expert B of the shipped
cohort 0-5, the others 0-3); the analyses read every score on the thesis' 0-3 scale, so a score
on another scale is kept as given in ``raw_score`` on ``raw_scale_max`` and its exact, unrounded
0-3 value stored beside it (4 / 5 as 2.4). Instructors rate only as the expert their account is
linked to (``expert_links``), admins as any expert.
"""

from __future__ import annotations

import math

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.reference_data import SCORE_SCALE
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import (
    Principal,
    ensure_can_read_subject,
    missing,
    subject_visibility,
)
from forceskill.services.assessment.expert_links import link_of, require_linked, require_rates_as
from forceskill.services.catalog.trials import get_trial
from forceskill.services.errors import Conflict, Forbidden, InvalidInput, NotFound
from forceskill.services.validation import MAX_TEXT, check_score, check_text
from forceskill.services.xapi import events as xapi_events
from forceskill.storage.models import Expert, Rating, Subject, Trial, UserRole

ANALYSIS_SCALE_MAX = SCORE_SCALE[1]
"""The 0-3 scale every analysis reads scores on (thesis Table A.1)."""


def list_experts(session: Session, principal: Principal) -> list[Expert]:
    """Every expert, by code (experts are site-wide, not per cohort)."""
    return list(session.scalars(select(Expert).order_by(Expert.code)))


def get_expert(session: Session, principal: Principal, expert_id: int) -> Expert:
    """One expert, or 404."""
    expert = session.get(Expert, expert_id)
    if expert is None:
        raise NotFound(f"no expert with id {expert_id}")
    return expert


def create_expert(
    session: Session, principal: Principal, *, code: str, name: str, scale_max: int = 3
) -> Expert:
    """A new expert scoring on 0..scale_max (instructors and admins)."""
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    if session.scalar(select(Expert.id).where(Expert.code == code)) is not None:
        raise Conflict(f"an expert with code {code!r} already exists")
    expert = Expert(code=code, name=name, scale_max=scale_max)
    session.add(expert)
    session.flush()
    audit.record(
        session, principal.user, "create", "expert", expert.id, code=code, scale_max=scale_max
    )
    return expert


def update_expert(session: Session, principal: Principal, expert_id: int, *, name: str) -> Expert:
    """Rename an expert (the scale is fixed once ratings may use it). Experts are site-wide:
    admins rename any, an instructor only the expert their account rates as (403 otherwise)."""
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    expert = get_expert(session, principal, expert_id)
    link = link_of(session, principal.user)
    if principal.role is not UserRole.ADMIN and (link is None or link.expert_id != expert.id):
        raise Forbidden("only an admin, or the account that rates as this expert, may rename it")
    old = expert.name
    expert.name = name
    session.flush()
    audit.record(session, principal.user, "update", "expert", expert.id, old={"name": old},
                 new={"name": name})  # fmt: skip
    return expert


def on_analysis_scale(score: float, scale_max: int) -> float:
    """A score on 0..scale_max in proportion on 0-3, not rounded (4 / 5 is 2.4).

    Multiplied before dividing, so a value with a short decimal form is the double nearest to
    it (4 * 3 / 5 is 2.4; 4 * (3 / 5) would be 2.4000000000000004). The shipped cohort keeps
    the whole 0-3 points Table A.1 prints beside expert B's raw scores (raw 2 -> 1, raw 3 -> 2:
    the thesis rounded and does not say how); only ratings entered here are converted so.
    """
    return score * ANALYSIS_SCALE_MAX / scale_max


def native_score(rating: Rating, expert: Expert) -> float | None:
    """The score on the expert's own scale: the raw score where one was kept, the score where
    the expert scores 0-3, else None (an imported 0-3 score whose raw value is not known)."""
    if rating.raw_scale_max is not None:
        return rating.raw_score
    return rating.score if expert.scale_max == rating.scale_max else None


def check_native_score(expert: Expert, score: object) -> float:
    """A finite whole point on the expert's scale 0..scale_max, else 422 naming the scale."""
    if isinstance(score, bool) or not isinstance(score, int | float) or not math.isfinite(score):
        raise InvalidInput(f"score must be a finite number on expert {expert.code}'s scale")
    if not (0 <= score <= expert.scale_max and float(score).is_integer()):
        raise InvalidInput(
            f"score {score:g} is not a whole point on expert {expert.code}'s scale "
            f"0-{expert.scale_max}"
        )
    return float(score)


def list_ratings(
    session: Session,
    principal: Principal,
    *,
    trial_id: int | None = None,
    expert_id: int | None = None,
) -> list[Rating]:
    """The ratings of the trials the caller may see, optionally of one trial or expert."""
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


def _check_entry_scales(
    expert: Expert,
    scale_min: float,
    scale_max: float,
    raw_score: float | None,
    raw_scale_max: float | None,
) -> None:
    """A data-entry score is on the 0-3 scale the analyses read; a score on the expert's own
    scale goes in ``raw_score`` on 0..``raw_scale_max`` (422 otherwise, nothing stored)."""
    if (scale_min, scale_max) != (0.0, float(ANALYSIS_SCALE_MAX)):
        raise InvalidInput(
            f"score is read on the 0-{ANALYSIS_SCALE_MAX} scale of every analysis "
            f"(scale_min 0, scale_max {ANALYSIS_SCALE_MAX}); a score on expert {expert.code}'s "
            "own scale goes in raw_score with raw_scale_max"
        )
    if (raw_score is None) != (raw_scale_max is None):
        raise InvalidInput("raw_score and raw_scale_max go together")
    if raw_score is not None and raw_scale_max is not None:
        check_score(raw_score, 0.0, raw_scale_max)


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
    """A rating on a stated scale, for data entry: admins as any expert, instructors as theirs."""
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    trial = get_trial(session, principal, trial_id)
    expert = get_expert(session, principal, expert_id)
    require_rates_as(session, principal, expert)
    check_score(score, scale_min, scale_max)
    _check_entry_scales(expert, scale_min, scale_max, raw_score, raw_scale_max)
    taken = session.scalar(
        select(Rating.id).where(Rating.expert_id == expert_id, Rating.trial_id == trial.id)
    )
    if taken is not None:
        raise Conflict("this expert has already rated this trial; update that rating instead")
    rating = Rating(
        expert_id=expert_id,
        trial_id=trial.id,
        score=score,
        scale_min=scale_min,
        scale_max=scale_max,
        raw_score=raw_score,
        raw_scale_max=raw_scale_max,
        comment=comment,
    )
    session.add(rating)
    session.flush()
    audit.record(session, principal.user, "create", "rating", rating.id, new=_values(rating))
    xapi_events.trial_rated(session, rating)
    return rating


def _values(rating: Rating) -> dict[str, object]:
    """What an audit row keeps of a rating: its score, raw score and comment."""
    return {"score": rating.score, "raw_score": rating.raw_score, "comment": rating.comment}


def _score_changed(old: dict[str, object], rating: Rating) -> bool:
    """Whether an update changed the score (a new xAPI statement), not only the comment."""
    return (old["score"], old["raw_score"]) != (rating.score, rating.raw_score)


def update_rating(
    session: Session, principal: Principal, rating_id: int, *, changes: dict[str, object]
) -> Rating:
    """Change a rating's 0-3 score or comment; the audit row keeps the old and new values.

    A new 0-3 score drops the raw score it was derived from (no longer known); rating on the
    expert's own scale is ``rate_trial``."""
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    rating = session.get(Rating, rating_id)
    if rating is None:
        raise missing("rating", rating_id)
    ensure_can_read_subject(
        session, principal, rating.trial.subject, as_missing=missing("rating", rating_id)
    )
    require_rates_as(session, principal, rating.expert)
    score = changes.get("score", rating.score)
    check_score(float(score) if isinstance(score, int | float) else None,
                rating.scale_min, rating.scale_max)  # fmt: skip
    old = _values(rating)
    for field, value in changes.items():
        setattr(rating, field, value)
    if "score" in changes and changes["score"] != old["score"]:
        rating.raw_score = rating.raw_scale_max = None
    session.flush()
    audit.record(session, principal.user, "update", "rating", rating.id, old=old,
                 new=_values(rating))  # fmt: skip
    if _score_changed(old, rating):
        xapi_events.trial_rated(session, rating)
    return rating


def my_rating(
    session: Session, principal: Principal, trial_id: int
) -> tuple[Expert | None, Rating | None]:
    """The expert the caller rates as (None if unlinked) and its rating of a visible trial."""
    trial = get_trial(session, principal, trial_id)
    link = link_of(session, principal.user)
    if link is None:
        return None, None
    rating = session.scalar(
        select(Rating).where(Rating.expert_id == link.expert_id, Rating.trial_id == trial.id)
    )
    return link.expert, rating


def rate_trial(
    session: Session, principal: Principal, trial_id: int, *, score: object, comment: str
) -> tuple[Rating, bool]:
    """Rate a visible trial as the caller's linked expert on that expert's scale, or change the
    rating (one per expert and trial). Returns the rating and whether it is new."""
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    trial = get_trial(session, principal, trial_id)
    expert = require_linked(session, principal.user)
    native = check_native_score(expert, score)
    check_text("comment", comment, MAX_TEXT, multiline=True)
    on_scale = expert.scale_max == ANALYSIS_SCALE_MAX
    values = {
        "score": native if on_scale else on_analysis_scale(native, expert.scale_max),
        "scale_min": 0.0,
        "scale_max": float(ANALYSIS_SCALE_MAX),
        "raw_score": None if on_scale else native,
        "raw_scale_max": None if on_scale else float(expert.scale_max),
        "comment": comment,
    }
    rating = session.scalar(
        select(Rating).where(Rating.expert_id == expert.id, Rating.trial_id == trial.id)
    )
    if rating is None:
        rating = Rating(expert_id=expert.id, trial_id=trial.id, **values)
        session.add(rating)
        session.flush()
        audit.record(session, principal.user, "create", "rating", rating.id,
                     expert=expert.code, trial=trial.label, new=_values(rating))  # fmt: skip
        xapi_events.trial_rated(session, rating)
        return rating, True
    old = _values(rating)
    for field, value in values.items():
        setattr(rating, field, value)
    session.flush()
    audit.record(session, principal.user, "update", "rating", rating.id,
                 expert=expert.code, trial=trial.label, old=old, new=_values(rating))  # fmt: skip
    if _score_changed(old, rating):
        xapi_events.trial_rated(session, rating)
    return rating, False
