"""Closing or reopening a campaign, and what closing settles: the trials still waiting for the
campaign's consensus under a progression criterion are judged then (their ratings incomplete,
the campaign part fails), instead of waiting for ratings that can no longer come."""

from __future__ import annotations

from sqlalchemy.orm import Session

from forceskill.services.accounts.access import Principal
from forceskill.services.campaigns import campaigns
from forceskill.services.progression import outcomes
from forceskill.storage.models_campaigns import Campaign, CampaignState


def set_campaign_state(
    session: Session, principal: Principal, campaign_id: int, *, state: CampaignState
) -> Campaign:
    """Close or reopen a campaign (its managers; audited); closing judges its waiting trials."""
    campaign = campaigns.set_state(session, principal, campaign_id, state=state)
    if state is CampaignState.CLOSED:
        outcomes.judge_closed_campaign(session, campaign.id)
    return campaign
