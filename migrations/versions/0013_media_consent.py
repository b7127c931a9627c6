"""Media: each subject's consent (video, research), tus uploads in progress, trial videos.

The bytes live in the media store (a folder or an S3 bucket); these tables hold consent,
upload progress and each video's key, hash, probe and sync.

Revision ID: 0013
Revises: 0012
"""

import sqlalchemy as sa
from alembic import op

revision = "0013"
down_revision = "0012"
branch_labels = None
depends_on = None


def _user_fk(table: str, column: str) -> sa.ForeignKeyConstraint:
    return sa.ForeignKeyConstraint(
        [column],
        ["user_account.id"],
        name=op.f(f"fk_{table}_{column}_user_account"),
        ondelete="SET NULL",
    )


def _cascade_fk(table: str, column: str, target: str) -> sa.ForeignKeyConstraint:
    return sa.ForeignKeyConstraint(
        [column],
        [f"{target}.id"],
        name=op.f(f"fk_{table}_{column}_{target}"),
        ondelete="CASCADE",
    )


def upgrade() -> None:
    op.create_table(
        "subject_consent",
        sa.Column("subject_id", sa.Integer(), nullable=False),
        sa.Column("video", sa.Boolean(), nullable=False),
        sa.Column("research", sa.Boolean(), nullable=False),
        sa.Column("recorded_by_id", sa.Integer(), nullable=True),
        sa.Column("recorded_at", sa.DateTime(timezone=True), nullable=False),
        _cascade_fk("subject_consent", "subject_id", "subject"),
        _user_fk("subject_consent", "recorded_by_id"),
        sa.PrimaryKeyConstraint("subject_id", name=op.f("pk_subject_consent")),
    )
    op.create_table(
        "media_upload",
        sa.Column("id", sa.String(length=32), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("created_by_id", sa.Integer(), nullable=True),
        sa.Column("length", sa.BigInteger(), nullable=True),
        sa.Column("received", sa.BigInteger(), nullable=False),
        sa.Column("parts", sa.JSON(), nullable=False),
        sa.Column("filetype", sa.String(length=64), nullable=False),
        sa.Column("offset_s", sa.Float(), nullable=True),
        sa.Column("sync_error_s", sa.Float(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("expires_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint(
            "received >= 0 AND (length IS NULL OR received <= length)",
            name=op.f("ck_media_upload_received_range"),
        ),
        _cascade_fk("media_upload", "trial_id", "trial"),
        _user_fk("media_upload", "created_by_id"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_media_upload")),
    )
    with op.batch_alter_table("media_upload", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_media_upload_trial_id"), ["trial_id"], unique=False)
        batch_op.create_index(
            batch_op.f("ix_media_upload_expires_at"), ["expires_at"], unique=False
        )
    op.create_table(
        "trial_video",
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("key", sa.String(length=255), nullable=False),
        sa.Column("poster_key", sa.String(length=255), nullable=True),
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("bytes", sa.BigInteger(), nullable=False),
        sa.Column("content_type", sa.String(length=64), nullable=False),
        sa.Column("container", sa.String(length=64), nullable=False),
        sa.Column("codec", sa.String(length=64), nullable=False),
        sa.Column("duration_s", sa.Float(), nullable=False),
        sa.Column("frame_count", sa.BigInteger(), nullable=False),
        sa.Column("offset_s", sa.Float(), nullable=False),
        sa.Column("sync_error_s", sa.Float(), nullable=True),
        sa.Column("created_by_id", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        _cascade_fk("trial_video", "trial_id", "trial"),
        _user_fk("trial_video", "created_by_id"),
        sa.PrimaryKeyConstraint("trial_id", name=op.f("pk_trial_video")),
    )
    with op.batch_alter_table("trial_video", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_trial_video_key"), ["key"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("trial_video", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_trial_video_key"))
    op.drop_table("trial_video")
    with op.batch_alter_table("media_upload", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_media_upload_expires_at"))
        batch_op.drop_index(batch_op.f("ix_media_upload_trial_id"))
    op.drop_table("media_upload")
    op.drop_table("subject_consent")
