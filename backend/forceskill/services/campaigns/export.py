"""A campaign's ratings as CSV in long form: one row per final rating and form item.

Columns: campaign, form and its version, the item's alias, the trial id (the export is for the
campaign's managers, who may see the trials), the rater's account id and name, the form item,
the score, the revision and when it was saved. Every text cell is formula-safe
(`services.text_out`); numbers stay numbers.
"""

from __future__ import annotations

import csv
import io

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services.accounts.access import Principal
from forceskill.services.campaigns.campaigns import campaign_form, managed_campaign
from forceskill.services.text_out import spreadsheet_row
from forceskill.storage.models import User
from forceskill.storage.models_campaigns import CampaignItem, CampaignRating

CSV_HEADER = (
    "campaign",
    "form",
    "form_version",
    "alias",
    "trial_id",
    "rater_id",
    "rater",
    "item",
    "score",
    "revision",
    "saved_at",
)


def export_csv(session: Session, principal: Principal, campaign_id: int) -> tuple[str, str]:
    """(file name, CSV text) of the campaign's final ratings, by alias, rater and form item."""
    campaign = managed_campaign(session, principal, campaign_id)
    form = campaign_form(session, campaign)
    rows = session.execute(
        select(CampaignRating, CampaignItem, User)
        .join(CampaignItem, CampaignItem.id == CampaignRating.item_id)
        .join(User, User.id == CampaignRating.rater_id)
        .where(CampaignRating.campaign_id == campaign.id, CampaignRating.final.is_(True))
        .order_by(CampaignItem.alias, User.id)
    )
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_HEADER)
    for rating, item, rater in rows:
        for form_item in form.items:
            writer.writerow(
                spreadsheet_row(
                    (
                        campaign.name,
                        rating.form_key,
                        rating.form_version,
                        item.alias,
                        item.trial_id,
                        rater.id,
                        rater.display_name,
                        form_item.key,
                        rating.scores[form_item.key],
                        rating.revision,
                        rating.updated_at.isoformat(),
                    )
                )
            )
    return f"campaign-{campaign.id}-ratings.csv", out.getvalue()
