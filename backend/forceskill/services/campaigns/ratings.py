"""A rater's ratings in a campaign: drafts saved as they type, one final per item, amendments
only with a reason, every final and amendment kept as a revision; each save audited.

Refusals change nothing: a score off its item's scale or a final missing items is 422; a
campaign closed or past its deadline, a second final without a reason, or a draft over a final
is 409.

The first final rating of an item may complete its consensus: a trial waiting for it under a
progression criterion is judged then, in the same transaction (``progression.outcomes``); an
amendment after that does not judge the trial again (an outcome is never rewritten).
"""

from __future__ import annotations

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal
from forceskill.services.campaigns.campaigns import CampaignClosed, campaign_form, is_open
from forceskill.services.campaigns.forms import check_scores
from forceskill.services.campaigns.queue import (
    assigned_item,
    own_rating,
    rater_campaign,
    rating_view,
)
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.progression import outcomes
from forceskill.services.validation import MAX_TEXT, check_text
from forceskill.storage.base import utcnow
from forceskill.storage.models_campaigns import CampaignRating, CampaignRatingRevision

MAX_REASON = 2000


class FinalAlready(Conflict):
    """A final rating sent again without a reason, or a draft over a final one."""

    code = "rating_final"


def save_rating(
    session: Session,
    principal: Principal,
    campaign_id: int,
    *,
    item_id: int,
    scores: dict[str, object],
    final: bool,
    comment: str,
    reason: str | None,
) -> dict[str, object]:
    """Save the caller's draft or final rating of an assigned item, or amend a final one."""
    campaign = rater_campaign(session, principal, campaign_id)
    item, _ = assigned_item(session, principal, campaign, item_id)
    if not is_open(campaign):
        raise CampaignClosed(f"campaign {campaign.id} is closed: no rating is saved")
    form = campaign_form(session, campaign)
    checked = check_scores(form, scores, final=final)
    check_text("comment", comment, MAX_TEXT, multiline=True)
    if reason is not None:
        check_text("reason", reason, MAX_REASON, min_length=1, multiline=True)
    rating = own_rating(session, item.id, principal.user.id, lock=True)
    amending = rating is not None and rating.final
    if amending and not final:
        raise FinalAlready("this item's rating is final: amend it with final and a reason")
    if amending and reason is None:
        raise FinalAlready("this item already has a final rating: an amendment needs a reason")
    if not amending and reason is not None:
        raise InvalidInput("a reason goes only with the amendment of a final rating")
    now = utcnow()
    if rating is None:
        rating = CampaignRating(
            campaign_id=campaign.id,
            item_id=item.id,
            rater_id=principal.user.id,
            form_key=form.key,
            form_version=form.version,
            created_at=now,
        )
        session.add(rating)
    rating.scores, rating.comment, rating.final, rating.updated_at = checked, comment, final, now
    if final:
        rating.revision = (rating.revision or 0) + 1
        rating.revisions.append(
            CampaignRatingRevision(
                revision=rating.revision,
                scores=checked,
                comment=comment,
                reason=reason or "",
                saved_at=now,
            )
        )
    else:
        rating.revision = 0
    try:
        session.flush()
    except IntegrityError:  # a concurrent first save of this item's rating was stored first
        raise Conflict(
            "another save of this rating arrived at the same moment; send it again"
        ) from None
    if final:  # the consensus may be complete now: judge a trial waiting for it
        outcomes.judge_rated_trial(session, campaign.id, item.trial_id)
    action = "amend" if amending else ("rate" if final else "save_draft")
    audit.record(
        session, principal.user, action, "campaign_rating", rating.id, campaign=campaign.id,
        item=item.id, form=f"{form.key} v{form.version}", scores=checked,
        **({"reason": reason} if amending else {}),
    )  # fmt: skip
    return {"item": item.id, "alias": item.alias} | rating_view(rating)
