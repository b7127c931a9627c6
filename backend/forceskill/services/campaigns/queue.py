"""A rater's queue: the next item, an assigned item with their own rating, its force view and
its video (where the trial has one).

Everything here answers a rater about their own assigned items only, and names an item by its
alias: never the trial's id, label, subject, group, date, a model output or another rater's
score. An item not assigned to the caller reads as missing (404).
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services.accounts.access import Principal, missing
from forceskill.services.assessment.fitting import trial_profiles
from forceskill.services.campaigns.campaigns import get_campaign, is_rater, rater_progress
from forceskill.services.errors import Forbidden
from forceskill.services.media import serving
from forceskill.storage.models import Trial
from forceskill.storage.models_campaigns import (
    Campaign,
    CampaignAssignment,
    CampaignItem,
    CampaignRating,
)
from forceskill.storage.models_media import TrialVideo
from forceskill.views.trial import force_profiles_figure


def rater_campaign(session: Session, principal: Principal, campaign_id: int) -> Campaign:
    """A campaign the caller rates in (a manager who is not one of its raters: 403)."""
    campaign = get_campaign(session, principal, campaign_id)
    if not is_rater(session, principal, campaign):
        raise Forbidden("only the campaign's raters have a queue")
    return campaign


def assigned_item(
    session: Session, principal: Principal, campaign: Campaign, item_id: int
) -> tuple[CampaignItem, CampaignAssignment]:
    """An item of the campaign assigned to the caller, else 404 as missing."""
    row = session.execute(
        select(CampaignItem, CampaignAssignment)
        .join(CampaignAssignment, CampaignAssignment.item_id == CampaignItem.id)
        .where(
            CampaignItem.id == item_id,
            CampaignItem.campaign_id == campaign.id,
            CampaignAssignment.rater_id == principal.user.id,
        )
    ).one_or_none()
    if row is None:
        raise missing("item", item_id)
    return row[0], row[1]


def own_rating(
    session: Session, item_id: int, rater_id: int, *, lock: bool = False
) -> CampaignRating | None:
    """The rater's rating of an item; ``lock`` holds its row (PostgreSQL) until the save ends,
    so two saves of one rating apply one after the other."""
    stmt = select(CampaignRating).where(
        CampaignRating.item_id == item_id, CampaignRating.rater_id == rater_id
    )
    return session.scalar(stmt.with_for_update() if lock else stmt)


def rating_view(rating: CampaignRating) -> dict[str, Any]:
    """The caller's own rating of an item with its kept revisions."""
    return {
        "scores": dict(rating.scores),
        "comment": rating.comment,
        "final": rating.final,
        "revision": rating.revision,
        "form_key": rating.form_key,
        "form_version": rating.form_version,
        "updated_at": rating.updated_at,
        "history": [
            {
                "revision": r.revision,
                "scores": dict(r.scores),
                "comment": r.comment,
                "reason": r.reason,
                "saved_at": r.saved_at,
            }
            for r in rating.revisions
        ],
    }


def item_view(
    session: Session,
    principal: Principal,
    campaign: Campaign,
    item: CampaignItem,
    assignment: CampaignAssignment,
) -> dict[str, Any]:
    """One queue item as its rater sees it: alias, place, progress, views and own rating."""
    done, total = rater_progress(session, campaign.id, principal.user.id)
    base = f"/api/v1/campaigns/{campaign.id}/items/{item.id}"
    rating = own_rating(session, item.id, principal.user.id)
    return {
        "item": item.id,
        "alias": item.alias,
        "position": assignment.position,
        "done": done,
        "total": total,
        "force_url": f"{base}/force",
        "video_url": f"{base}/video" if session.get(TrialVideo, item.trial_id) else None,
        "rating": None if rating is None else rating_view(rating),
    }


def next_item(session: Session, principal: Principal, campaign_id: int) -> dict[str, Any] | None:
    """The first item of the caller's order without a final rating; None when all are final."""
    campaign = rater_campaign(session, principal, campaign_id)
    finals = select(CampaignRating.item_id).where(
        CampaignRating.rater_id == principal.user.id,
        CampaignRating.campaign_id == campaign.id,
        CampaignRating.final.is_(True),
    )
    row = session.execute(
        select(CampaignItem, CampaignAssignment)
        .join(CampaignAssignment, CampaignAssignment.item_id == CampaignItem.id)
        .where(
            CampaignAssignment.campaign_id == campaign.id,
            CampaignAssignment.rater_id == principal.user.id,
            CampaignItem.id.not_in(finals),
        )
        .order_by(CampaignAssignment.position)
        .limit(1)
    ).one_or_none()
    if row is None:
        return None
    return item_view(session, principal, campaign, row[0], row[1])


def my_queue(session: Session, principal: Principal, campaign_id: int) -> list[dict[str, Any]]:
    """The caller's items in their order: alias, place, and whether (and how often) final."""
    campaign = rater_campaign(session, principal, campaign_id)
    rows = session.execute(
        select(CampaignItem, CampaignAssignment, CampaignRating)
        .join(CampaignAssignment, CampaignAssignment.item_id == CampaignItem.id)
        .outerjoin(
            CampaignRating,
            (CampaignRating.item_id == CampaignItem.id)
            & (CampaignRating.rater_id == principal.user.id),
        )
        .where(
            CampaignAssignment.campaign_id == campaign.id,
            CampaignAssignment.rater_id == principal.user.id,
        )
        .order_by(CampaignAssignment.position)
    )
    return [
        {
            "item": item.id,
            "alias": item.alias,
            "position": assignment.position,
            "final": rating is not None and rating.final,
            "revision": 0 if rating is None else rating.revision,
        }
        for item, assignment, rating in rows
    ]


def get_item(
    session: Session, principal: Principal, campaign_id: int, item_id: int
) -> dict[str, Any]:
    """An item assigned to the caller (to review or amend a final rating)."""
    campaign = rater_campaign(session, principal, campaign_id)
    item, assignment = assigned_item(session, principal, campaign, item_id)
    return item_view(session, principal, campaign, item, assignment)


def force_view(
    session: Session, principal: Principal, campaign_id: int, item_id: int
) -> dict[str, Any]:
    """The item's force profiles as a figure titled by nothing of the trial, without any model
    output (no window mark either)."""
    campaign = rater_campaign(session, principal, campaign_id)
    item, _ = assigned_item(session, principal, campaign, item_id)
    trial = session.get_one(Trial, item.trial_id)
    profiles, _scale = trial_profiles(trial)
    calibrated = trial.calibrated and all(i.force_n is not None for i in trial.incisions)
    figure = force_profiles_figure(
        profiles.tolist(),
        1.0 / trial.sample_rate_hz,
        "newton" if calibrated else "normalised",
        sides=[i.side.value for i in trial.incisions],
    )
    return {"item": item.id, "alias": item.alias, "force": figure}


def item_video(
    session: Session, principal: Principal, campaign_id: int, item_id: int, range_: str | None
) -> serving.Served:
    """The item's video for its rater (campaign-scoped: the URL names no trial), or the range
    asked for; 404 when the item is not theirs or has no video."""
    campaign = rater_campaign(session, principal, campaign_id)
    item, _ = assigned_item(session, principal, campaign, item_id)
    row = session.get(TrialVideo, item.trial_id)
    if row is None:
        raise missing("video of item", item.id)
    return serving.served(row, range_)
