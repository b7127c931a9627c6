"""Campaigns: made by instructors and admins from visible trials and rater accounts, seen by
their managers in full and by their raters only as a blinded queue.

A campaign's managers are admins and the account that made it. Its raters are instructor or
``rater`` accounts. Anyone else reads a campaign as missing (404). A campaign is open until a
manager closes it or its deadline passes; after that no rating is saved (409).
"""

from __future__ import annotations

import secrets
from collections import Counter
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, missing, subject_visibility
from forceskill.services.campaigns.assignment import (
    aliases,
    balanced_assignment,
    item_order,
    rater_order,
)
from forceskill.services.campaigns.forms import Form, get_form
from forceskill.services.errors import Conflict, Forbidden, InvalidInput
from forceskill.storage.base import utcnow
from forceskill.storage.models import Incision, Subject, Trial, TrialStatus, User, UserRole
from forceskill.storage.models_campaigns import (
    Campaign,
    CampaignAssignment,
    CampaignItem,
    CampaignRater,
    CampaignRating,
    CampaignState,
)

MAX_TRIALS = 2000
MAX_RATERS = 100
MAX_SEED = 2**31 - 1
RATER_ROLES = (UserRole.INSTRUCTOR, UserRole.RATER)


class CampaignClosed(Conflict):
    """A rating sent to a campaign that is closed or past its deadline."""

    code = "campaign_closed"


def is_open(campaign: Campaign, now: datetime | None = None) -> bool:
    """Open and, if it has a deadline, before it."""
    now = now or utcnow()
    return campaign.state is CampaignState.OPEN and (
        campaign.deadline is None or now < campaign.deadline
    )


def is_manager(principal: Principal, campaign: Campaign) -> bool:
    return principal.role is UserRole.ADMIN or campaign.created_by_id == principal.user.id


def is_rater(session: Session, principal: Principal, campaign: Campaign) -> bool:
    return session.get(CampaignRater, (campaign.id, principal.user.id)) is not None


def require_campaign_role(principal: Principal) -> None:
    """Trainees take no part in campaigns (403); admins, instructors and raters do."""
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR, UserRole.RATER)


def get_campaign(session: Session, principal: Principal, campaign_id: int) -> Campaign:
    """A campaign its manager or one of its raters may see; 404 to anyone else (403 to a
    trainee, who takes part in none)."""
    require_campaign_role(principal)
    campaign = session.get(Campaign, campaign_id)
    if campaign is None or not (
        is_manager(principal, campaign) or is_rater(session, principal, campaign)
    ):
        raise missing("campaign", campaign_id)
    return campaign


def managed_campaign(session: Session, principal: Principal, campaign_id: int) -> Campaign:
    """A campaign the caller manages (a rater of it is refused with 403); while it is open its
    own raters are refused even as managers, so no rater sees results before rating."""
    campaign = get_campaign(session, principal, campaign_id)
    if not is_manager(principal, campaign):
        raise Forbidden("only the campaign's managers may do this")
    if is_open(campaign) and is_rater(session, principal, campaign):
        raise Forbidden("a rater of an open campaign does not see its results")
    return campaign


def campaign_form(session: Session, campaign: Campaign) -> Form:
    return get_form(session, campaign.form_key, campaign.form_version)


def _unique(what: str, ids: Sequence[int], high: int) -> list[int]:
    if not 1 <= len(ids) <= high:
        raise InvalidInput(f"{what} must list 1 to {high} ids")
    repeated = sorted(i for i, n in Counter(ids).items() if n > 1)
    if repeated:
        raise InvalidInput(f"{what} lists {repeated[0]} more than once")
    return list(ids)


def _check_trials(session: Session, principal: Principal, trial_ids: list[int]) -> list[Trial]:
    """The trials, in the order given, each visible to the caller (else 404 as missing) and
    with a completed recording (else 422); two queries whatever their number."""
    visible = {
        t.id: t
        for t in session.scalars(
            select(Trial)
            .join(Subject)
            .where(Trial.id.in_(trial_ids), subject_visibility(principal))
        )
    }
    recorded = set(
        session.scalars(select(Incision.trial_id).where(Incision.trial_id.in_(visible)).distinct())
    )
    for trial_id in trial_ids:
        if trial_id not in visible:
            raise missing("trial", trial_id)
        if visible[trial_id].status is TrialStatus.RECORDING or trial_id not in recorded:
            raise InvalidInput(f"trial {trial_id} has no completed recording to rate")
    return [visible[i] for i in trial_ids]


def _check_raters(session: Session, rater_ids: list[int]) -> list[User]:
    users = {u.id: u for u in session.scalars(select(User).where(User.id.in_(rater_ids)))}
    for rater_id in rater_ids:
        user = users.get(rater_id)
        if user is None or not user.is_active or user.role not in RATER_ROLES:
            raise InvalidInput(f"user {rater_id} is not an active instructor or rater account")
    return [users[i] for i in rater_ids]


def create_campaign(
    session: Session,
    principal: Principal,
    *,
    name: str,
    form_key: str,
    form_version: int | None,
    trial_ids: Sequence[int],
    rater_ids: Sequence[int],
    ratings_per_trial: int,
    deadline: datetime | None = None,
    seed: int | None = None,
) -> Campaign:
    """A new open campaign: items under aliases, a balanced assignment, each rater's order."""
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    form = get_form(session, form_key, form_version)
    trials = _check_trials(session, principal, _unique("trial_ids", trial_ids, MAX_TRIALS))
    raters = _check_raters(session, _unique("rater_ids", rater_ids, MAX_RATERS))
    if not 1 <= ratings_per_trial <= len(raters):
        raise InvalidInput(f"ratings_per_trial must be from 1 to the {len(raters)} raters")
    if deadline is not None and deadline <= utcnow():
        raise InvalidInput("the deadline must be in the future")
    deadline = None if deadline is None else deadline.astimezone(UTC)  # stored and read as UTC
    seed = secrets.randbelow(MAX_SEED + 1) if seed is None else seed
    campaign = Campaign(
        name=name,
        form_key=form.key,
        form_version=form.version,
        ratings_per_trial=ratings_per_trial,
        seed=seed,
        state=CampaignState.OPEN,
        deadline=deadline,
        created_by_id=principal.user.id,
    )
    session.add(campaign)
    session.flush()
    _lay_out(session, campaign, trials, raters)
    audit.record(
        session, principal.user, "create", "campaign", campaign.id, name=name,
        form=f"{form.key} v{form.version}", trials=len(trials), raters=[r.id for r in raters],
        ratings_per_trial=ratings_per_trial, seed=seed,
    )  # fmt: skip
    return campaign


def _lay_out(session: Session, campaign: Campaign, trials: list[Trial], raters: list[User]) -> None:
    """Items in a seeded order (their ids say nothing of the trials' order), the assignment and
    every rater's shuffled queue."""
    seed = campaign.seed
    names = aliases(len(trials), seed)
    items = []
    for place, index in enumerate(item_order(len(trials), seed)):
        item = CampaignItem(campaign_id=campaign.id, trial_id=trials[index].id, alias=names[place])
        session.add(item)
        items.append(item)
    for rater in raters:
        session.add(CampaignRater(campaign_id=campaign.id, user_id=rater.id))
    session.flush()
    chosen = balanced_assignment(len(items), len(raters), campaign.ratings_per_trial, seed)
    queues: dict[int, list[CampaignItem]] = {r.id: [] for r in raters}
    for item, picked in zip(items, chosen, strict=True):
        for r in picked:
            queues[raters[r].id].append(item)
    for rater_id, queue in queues.items():
        for position, index in enumerate(rater_order(len(queue), seed, rater_id), start=1):
            session.add(
                CampaignAssignment(
                    item_id=queue[index].id,
                    rater_id=rater_id,
                    campaign_id=campaign.id,
                    position=position,
                )
            )
    session.flush()


def set_state(
    session: Session, principal: Principal, campaign_id: int, *, state: CampaignState
) -> Campaign:
    """Close or reopen a campaign (its managers); audited."""
    campaign = get_campaign(session, principal, campaign_id)
    if not is_manager(principal, campaign):
        raise Forbidden("only the campaign's managers may do this")
    old = campaign.state
    campaign.state = state
    campaign.closed_at = utcnow() if state is CampaignState.CLOSED else None
    session.flush()
    audit.record(session, principal.user, "set_state", "campaign", campaign.id,
                 old=old.value, new=state.value)  # fmt: skip
    return campaign


def rater_progress(session: Session, campaign_id: int, rater_id: int) -> tuple[int, int]:
    """(final ratings, assigned items) of one rater."""
    total = session.scalar(
        select(func.count())
        .select_from(CampaignAssignment)
        .where(
            CampaignAssignment.campaign_id == campaign_id, CampaignAssignment.rater_id == rater_id
        )
    )
    done = session.scalar(
        select(func.count())
        .select_from(CampaignRating)
        .where(
            CampaignRating.campaign_id == campaign_id,
            CampaignRating.rater_id == rater_id,
            CampaignRating.final.is_(True),
        )
    )
    return int(done or 0), int(total or 0)


def describe(session: Session, principal: Principal, campaign: Campaign) -> dict[str, Any]:
    """What the caller may read of a campaign: a rater their own progress and the form, a
    manager besides the trials, the seed and every rater's progress."""
    form = campaign_form(session, campaign)
    rater = is_rater(session, principal, campaign)
    data: dict[str, Any] = {
        "id": campaign.id,
        "name": campaign.name,
        "state": (CampaignState.OPEN if is_open(campaign) else CampaignState.CLOSED).value,
        "deadline": campaign.deadline,
        "ratings_per_trial": campaign.ratings_per_trial,
        "form": form.to_dict(),
        "n_items": len(campaign.items),
        "my_progress": None,
        "manager": None,
    }
    if rater:
        done, total = rater_progress(session, campaign.id, principal.user.id)
        data["my_progress"] = {"done": done, "total": total}
    if is_manager(principal, campaign):
        raters = session.scalars(
            select(User)
            .join(CampaignRater, CampaignRater.user_id == User.id)
            .where(CampaignRater.campaign_id == campaign.id)
            .order_by(User.id)
        )
        progress = []
        for user in raters:
            done, total = rater_progress(session, campaign.id, user.id)
            progress.append(
                {"id": user.id, "display_name": user.display_name, "done": done, "total": total}
            )
        data["manager"] = {
            "seed": campaign.seed,
            "created_at": campaign.created_at,
            "closed_at": campaign.closed_at,
            "trial_ids": sorted(i.trial_id for i in campaign.items),
            "raters": progress,
            "ratings_final": sum(p["done"] for p in progress),
            "ratings_needed": campaign.ratings_per_trial * len(campaign.items),
        }
    return data


def list_campaigns(session: Session, principal: Principal) -> list[Campaign]:
    """The campaigns the caller manages or rates in, newest first."""
    require_campaign_role(principal)
    stmt = select(Campaign).order_by(Campaign.id.desc())
    if principal.role is not UserRole.ADMIN:
        rates = select(CampaignRater.campaign_id).where(CampaignRater.user_id == principal.user.id)
        stmt = stmt.where((Campaign.created_by_id == principal.user.id) | Campaign.id.in_(rates))
    return list(session.scalars(stmt.limit(500)))


def list_raters(session: Session, principal: Principal) -> list[User]:
    """The active accounts a campaign may name as raters (instructors and raters), by name."""
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    return list(
        session.scalars(
            select(User)
            .where(User.is_active.is_(True), User.role.in_(RATER_ROLES))
            .order_by(User.display_name, User.id)
        )
    )
