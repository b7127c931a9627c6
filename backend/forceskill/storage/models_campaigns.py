"""The tables of rating campaigns: site-defined forms, campaigns, their blinded items, each
rater's queue, and the ratings with their history (docs/campaigns.md).

A rating keeps the form key and version it was given on, and a final rating is changed only by
an amendment with a reason, each kept as a revision.
"""

from __future__ import annotations

import enum
from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    ForeignKey,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column, relationship

from forceskill.storage.base import Base, str_enum, utcnow


class CampaignState(enum.StrEnum):
    """Whether raters may still save ratings (a passed deadline closes a campaign too)."""

    OPEN = "open"
    CLOSED = "closed"


class RatingForm(Base):
    """One version of a site-defined form: its items, each with a whole-point scale and anchors.

    The built-in forms (OSATS, the thesis' scales) live in code, ``services/campaigns/forms.py``.
    """

    __tablename__ = "rating_form"
    __table_args__ = (
        UniqueConstraint("key", "version", name="uq_rating_form_key_version"),
        CheckConstraint("version >= 1", name="version_positive"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    key: Mapped[str] = mapped_column(String(64))
    version: Mapped[int] = mapped_column(Integer)
    name: Mapped[str] = mapped_column(String(120))
    description: Mapped[str] = mapped_column(Text, default="")
    items: Mapped[list[Any]] = mapped_column(JSON)
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL")
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Campaign(Base):
    """A blinded rating campaign: one form version, its trials, raters and ratings per trial.

    ``seed`` is recorded so the assignment, the aliases and each rater's order can be redone.
    """

    __tablename__ = "campaign"
    __table_args__ = (
        CheckConstraint("ratings_per_trial >= 1", name="ratings_per_trial_positive"),
        CheckConstraint("form_version >= 1", name="form_version_positive"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(120))
    form_key: Mapped[str] = mapped_column(String(64))
    form_version: Mapped[int] = mapped_column(Integer)
    ratings_per_trial: Mapped[int] = mapped_column(Integer)
    seed: Mapped[int] = mapped_column(Integer)
    state: Mapped[CampaignState] = mapped_column(str_enum(CampaignState))
    deadline: Mapped[datetime | None]
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL")
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    closed_at: Mapped[datetime | None]

    items: Mapped[list[CampaignItem]] = relationship(
        back_populates="campaign", order_by="CampaignItem.id", cascade="all, delete-orphan"
    )


class CampaignItem(Base):
    """One trial of a campaign under its alias: what every rater of the trial sees as its name."""

    __tablename__ = "campaign_item"
    __table_args__ = (
        UniqueConstraint("campaign_id", "trial_id", name="uq_campaign_item_campaign_id_trial_id"),
        UniqueConstraint("campaign_id", "alias", name="uq_campaign_item_campaign_id_alias"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    campaign_id: Mapped[int] = mapped_column(ForeignKey("campaign.id", ondelete="CASCADE"))
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"))
    alias: Mapped[str] = mapped_column(String(16))

    campaign: Mapped[Campaign] = relationship(back_populates="items")


class CampaignRater(Base):
    """An account rating in a campaign (an instructor or a ``rater``)."""

    __tablename__ = "campaign_rater"

    campaign_id: Mapped[int] = mapped_column(
        ForeignKey("campaign.id", ondelete="CASCADE"), primary_key=True
    )
    user_id: Mapped[int] = mapped_column(
        ForeignKey("user_account.id", ondelete="CASCADE"), primary_key=True
    )


class CampaignAssignment(Base):
    """One item in one rater's queue, at its place in that rater's shuffled order."""

    __tablename__ = "campaign_assignment"
    __table_args__ = (
        UniqueConstraint(
            "campaign_id", "rater_id", "position", name="uq_campaign_assignment_position"
        ),
    )

    item_id: Mapped[int] = mapped_column(
        ForeignKey("campaign_item.id", ondelete="CASCADE"), primary_key=True
    )
    rater_id: Mapped[int] = mapped_column(
        ForeignKey("user_account.id", ondelete="CASCADE"), primary_key=True
    )
    campaign_id: Mapped[int] = mapped_column(ForeignKey("campaign.id", ondelete="CASCADE"))
    position: Mapped[int] = mapped_column(Integer)


class CampaignRating(Base):
    """A rater's rating of one item: a draft until final; ``revision`` counts finals kept."""

    __tablename__ = "campaign_rating"
    __table_args__ = (
        UniqueConstraint("item_id", "rater_id", name="uq_campaign_rating_item_id_rater_id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    campaign_id: Mapped[int] = mapped_column(ForeignKey("campaign.id", ondelete="CASCADE"))
    item_id: Mapped[int] = mapped_column(ForeignKey("campaign_item.id", ondelete="CASCADE"))
    rater_id: Mapped[int] = mapped_column(ForeignKey("user_account.id", ondelete="CASCADE"))
    form_key: Mapped[str] = mapped_column(String(64))
    form_version: Mapped[int] = mapped_column(Integer)
    scores: Mapped[dict[str, Any]] = mapped_column(JSON)
    comment: Mapped[str] = mapped_column(Text, default="")
    final: Mapped[bool] = mapped_column(Boolean, default=False)
    revision: Mapped[int] = mapped_column(Integer, default=0)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)

    revisions: Mapped[list[CampaignRatingRevision]] = relationship(
        order_by="CampaignRatingRevision.revision", cascade="all, delete-orphan"
    )


class CampaignRatingRevision(Base):
    """A final rating as submitted (revision 1) or amended (2, 3, ... with the reason)."""

    __tablename__ = "campaign_rating_revision"
    __table_args__ = (
        UniqueConstraint("rating_id", "revision", name="uq_campaign_rating_revision_revision"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    rating_id: Mapped[int] = mapped_column(ForeignKey("campaign_rating.id", ondelete="CASCADE"))
    revision: Mapped[int] = mapped_column(Integer)
    scores: Mapped[dict[str, Any]] = mapped_column(JSON)
    comment: Mapped[str] = mapped_column(Text, default="")
    reason: Mapped[str] = mapped_column(Text, default="")
    saved_at: Mapped[datetime] = mapped_column(default=utcnow)
