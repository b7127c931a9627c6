"""The tables of media: each subject's consent, uploads in progress (tus), and trial videos.

The bytes live in the media store (a folder or an S3 bucket, `services/media/store.py`); these
rows hold what the database must know: who consented when, how far an upload got and which
staged parts hold its bytes, and each stored video's key, hash, probe and sync.
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import JSON, BigInteger, Boolean, CheckConstraint, Float, ForeignKey, String
from sqlalchemy.orm import Mapped, mapped_column

from forceskill.storage.base import Base, utcnow


class SubjectConsent(Base):
    """A subject's consent to video and, separately, to research use; who recorded it, when.

    No row: neither was given.
    """

    __tablename__ = "subject_consent"

    subject_id: Mapped[int] = mapped_column(
        ForeignKey("subject.id", ondelete="CASCADE"), primary_key=True
    )
    video: Mapped[bool] = mapped_column(Boolean)
    research: Mapped[bool] = mapped_column(Boolean)
    recorded_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL")
    )
    recorded_at: Mapped[datetime] = mapped_column(default=utcnow)


class MediaUpload(Base):
    """A tus upload in progress: its declared length, the bytes received, its staged parts.

    ``parts`` lists the store's staged part names in offset order; a PATCH adds one and moves
    ``received`` in one conditional update, so two PATCHes at one offset never both count.
    """

    __tablename__ = "media_upload"
    __table_args__ = (
        CheckConstraint(
            "received >= 0 AND (length IS NULL OR received <= length)", name="received_range"
        ),
    )

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"), index=True)
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL")
    )
    length: Mapped[int | None] = mapped_column(
        BigInteger, doc="None: deferred (tus creation-defer-length) until a PATCH declares it"
    )
    received: Mapped[int] = mapped_column(BigInteger, default=0)
    parts: Mapped[list[str]] = mapped_column(JSON, default=list)
    filetype: Mapped[str] = mapped_column(String(64))
    offset_s: Mapped[float | None] = mapped_column(Float)
    sync_error_s: Mapped[float | None] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[datetime] = mapped_column(index=True)


class TrialVideo(Base):
    """The video of a trial: its content-addressed key in the store, probe and sync.

    ``offset_s`` is the video's time at the trial's force t = 0; ``sync_error_s`` its estimated
    error (None: given by the uploader without one).
    """

    __tablename__ = "trial_video"

    trial_id: Mapped[int] = mapped_column(
        ForeignKey("trial.id", ondelete="CASCADE"), primary_key=True
    )
    key: Mapped[str] = mapped_column(String(255), index=True)
    poster_key: Mapped[str | None] = mapped_column(String(255))
    sha256: Mapped[str] = mapped_column(String(64))
    bytes: Mapped[int] = mapped_column(BigInteger)
    content_type: Mapped[str] = mapped_column(String(64))
    container: Mapped[str] = mapped_column(String(64))
    codec: Mapped[str] = mapped_column(String(64))
    duration_s: Mapped[float] = mapped_column(Float)
    frame_count: Mapped[int] = mapped_column(BigInteger)
    offset_s: Mapped[float] = mapped_column(Float, default=0.0)
    sync_error_s: Mapped[float | None] = mapped_column(Float)
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL")
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
