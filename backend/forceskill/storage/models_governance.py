"""The tables of data governance: the site's retention policy and each subject's legal hold.

The policy is one row (``id`` 1; none: nothing is deleted for age, except videos by
``FORCESKILL_VIDEO_RETENTION_DAYS``); a subject under a legal hold has a row here, and nothing
of theirs is deleted by retention or erasure while it stands (docs/governance.md).
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import CheckConstraint, ForeignKey, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from forceskill.storage.base import Base, utcnow

MAX_DAYS = 36_500
RETENTION_KINDS = ("trials", "samples", "videos", "audit")


def _days_range(kind: str) -> CheckConstraint:
    column = f"{kind}_days"
    return CheckConstraint(
        f"{column} IS NULL OR {column} BETWEEN 1 AND {MAX_DAYS}", name=f"{column}_range"
    )


class RetentionPolicy(Base):
    """Days after which the site deletes each kind of data (None: kept).

    ``trials_days``: a trial (not recording) with everything of it, counted from its creation;
    ``samples_days``: a trial's raw stream chunks (its incisions stay); ``videos_days``: a
    trial's video; ``audit_days``: audit rows, counted from when they were written.
    """

    __tablename__ = "retention_policy"
    __table_args__ = (
        *(_days_range(kind) for kind in RETENTION_KINDS),
        CheckConstraint("id = 1", name="one_row"),
    )

    id: Mapped[int] = mapped_column(primary_key=True, default=1)
    trials_days: Mapped[int | None] = mapped_column(Integer)
    samples_days: Mapped[int | None] = mapped_column(Integer)
    videos_days: Mapped[int | None] = mapped_column(Integer)
    audit_days: Mapped[int | None] = mapped_column(Integer)
    updated_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL")
    )
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)


class LegalHold(Base):
    """A subject whose data must be kept (litigation, an inquiry): why, who set it, when."""

    __tablename__ = "legal_hold"

    subject_id: Mapped[int] = mapped_column(
        ForeignKey("subject.id", ondelete="CASCADE"), primary_key=True
    )
    reason: Mapped[str] = mapped_column(String(200))
    set_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL")
    )
    set_at: Mapped[datetime] = mapped_column(default=utcnow)
