"""Feedback schedules: a cohort's default, a subject's override, and each trial's own.

A trial keeps the schedule in force when its recording started, so later changes never rewrite
what it was shown. Trials recorded before this revision have no row and read as ``continuous``
(what the live page gave them).

Revision ID: 0010
Revises: 0009
"""

import sqlalchemy as sa
from alembic import op

revision = "0010"
down_revision = "0009"
branch_labels = None
depends_on = None

KINDS = ("continuous", "bandwidth", "faded", "summary", "none")
SOURCES = ("default", "cohort", "subject", "retention")


def _enum(values: tuple[str, ...], name: str) -> sa.Enum:
    return sa.Enum(*values, name=name, native_enum=False, create_constraint=True, length=32)


def upgrade() -> None:
    op.create_table(
        "cohort_feedback_schedule",
        sa.Column("cohort_id", sa.Integer(), nullable=False),
        sa.Column("kind", _enum(KINDS, "feedbackkind"), nullable=False),
        sa.Column("retention_days", sa.Integer(), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint(
            "retention_days BETWEEN 1 AND 365",
            name=op.f("ck_cohort_feedback_schedule_retention_days_range"),
        ),
        sa.ForeignKeyConstraint(
            ["cohort_id"],
            ["cohort.id"],
            name=op.f("fk_cohort_feedback_schedule_cohort_id_cohort"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("cohort_id", name=op.f("pk_cohort_feedback_schedule")),
    )
    op.create_table(
        "subject_feedback_schedule",
        sa.Column("subject_id", sa.Integer(), nullable=False),
        sa.Column("kind", _enum(KINDS, "feedbackkind"), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["subject_id"],
            ["subject.id"],
            name=op.f("fk_subject_feedback_schedule_subject_id_subject"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("subject_id", name=op.f("pk_subject_feedback_schedule")),
    )
    op.create_table(
        "trial_feedback",
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("kind", _enum(KINDS, "feedbackkind"), nullable=False),
        sa.Column("source", _enum(SOURCES, "schedulesource"), nullable=False),
        sa.Column("faded_share", sa.Float(), nullable=True),
        sa.Column("band_low_n", sa.Float(), nullable=True),
        sa.Column("band_high_n", sa.Float(), nullable=True),
        sa.Column("retention_test", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint(
            "faded_share IS NULL OR faded_share BETWEEN 0 AND 1",
            name=op.f("ck_trial_feedback_share_range"),
        ),
        sa.ForeignKeyConstraint(
            ["trial_id"],
            ["trial.id"],
            name=op.f("fk_trial_feedback_trial_id_trial"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("trial_id", name=op.f("pk_trial_feedback")),
    )


def downgrade() -> None:
    op.drop_table("trial_feedback")
    op.drop_table("subject_feedback_schedule")
    op.drop_table("cohort_feedback_schedule")
