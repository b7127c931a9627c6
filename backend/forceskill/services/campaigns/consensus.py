"""A trial's consensus rating in a campaign, as a progression criterion reads it (issue 24 item 1).

The consensus is the mean of the raters' final totals, each put on the analyses' 0-3 scale in
proportion to the form's total range (as ``to_reference`` learns them), once the item has the
campaign's ``ratings_per_trial`` final ratings; before that there is none. Reads only.
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.reference_data import SCORE_SCALE
from forceskill.services.campaigns.campaigns import campaign_form, is_open
from forceskill.storage.models_campaigns import Campaign, CampaignItem, CampaignRating


@dataclass(frozen=True)
class Consensus:
    """Where a trial stands in a campaign: an item of it or not, its final ratings and the
    number needed, the consensus (0-3) once they are in, and whether ratings can still come."""

    in_campaign: bool
    n_final: int
    needed: int
    value: float | None
    open: bool

    @property
    def waiting(self) -> bool:
        """An item without its consensus yet whose campaign can still give it."""
        return self.in_campaign and self.value is None and self.open


def trial_consensus(session: Session, campaign_id: int, trial_id: int) -> Consensus:
    """The consensus of ``trial_id`` in the campaign (not an item of it when the campaign is
    gone or does not hold the trial)."""
    campaign = session.get(Campaign, campaign_id)
    item = (
        None
        if campaign is None
        else session.scalar(
            select(CampaignItem.id).where(
                CampaignItem.campaign_id == campaign_id, CampaignItem.trial_id == trial_id
            )
        )
    )
    if campaign is None or item is None:
        return Consensus(False, 0, 0, None, False)
    form = campaign_form(session, campaign)
    low, high = form.total_range
    finals = session.scalars(
        select(CampaignRating.scores).where(
            CampaignRating.item_id == item, CampaignRating.final.is_(True)
        )
    ).all()
    on_scale = [
        (sum(scores[i.key] for i in form.items) - low) * SCORE_SCALE[1] / (high - low)
        for scores in finals
    ]
    value = sum(on_scale) / len(on_scale) if len(on_scale) >= campaign.ratings_per_trial else None
    return Consensus(True, len(on_scale), campaign.ratings_per_trial, value, is_open(campaign))
