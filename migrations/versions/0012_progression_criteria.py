"""Progression criteria: each version an instructor sets per cohort, each trial's outcome, and
the trainee's goal and self-assessment of a trial.

A criterion is never edited, a new one is a new version; an outcome names the version in force
when the trial's fit was stored. Trials fitted before this revision have no outcome.

Revision ID: 0012
Revises: 0011
"""

import sqlalchemy as sa
from alembic import op

revision = "0012"
down_revision = "0011"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "progression_criterion",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("cohort_id", sa.Integer(), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("rule", sa.JSON(), nullable=False),
        sa.Column("streak", sa.Integer(), nullable=False),
        sa.Column("acceptable", sa.Float(), nullable=False),
        sa.Column("unacceptable", sa.Float(), nullable=False),
        sa.Column("limits", sa.JSON(), nullable=False),
        sa.Column("gaussian", sa.JSON(), nullable=True),
        sa.Column("stuck_window", sa.Integer(), nullable=False),
        sa.Column("created_by_id", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint(
            "streak BETWEEN 1 AND 20", name=op.f("ck_progression_criterion_streak_range")
        ),
        sa.CheckConstraint(
            "acceptable > 0 AND acceptable < unacceptable",
            name=op.f("ck_progression_criterion_rates_order"),
        ),
        sa.CheckConstraint(
            "unacceptable < 1", name=op.f("ck_progression_criterion_unacceptable_range")
        ),
        sa.CheckConstraint(
            "stuck_window BETWEEN 2 AND 50",
            name=op.f("ck_progression_criterion_stuck_window_range"),
        ),
        sa.ForeignKeyConstraint(
            ["cohort_id"],
            ["cohort.id"],
            name=op.f("fk_progression_criterion_cohort_id_cohort"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["created_by_id"],
            ["user_account.id"],
            name=op.f("fk_progression_criterion_created_by_id_user_account"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_progression_criterion")),
        sa.UniqueConstraint(
            "cohort_id", "version", name=op.f("uq_progression_criterion_cohort_id")
        ),
    )
    op.create_table(
        "trial_outcome",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("model_fit_id", sa.Integer(), nullable=False),
        sa.Column("criterion_id", sa.Integer(), nullable=False),
        sa.Column("success", sa.Boolean(), nullable=False),
        sa.Column("score", sa.Float(), nullable=True),
        sa.Column("score_low", sa.Float(), nullable=True),
        sa.Column("detail", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["trial_id"],
            ["trial.id"],
            name=op.f("fk_trial_outcome_trial_id_trial"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["model_fit_id"],
            ["model_fit.id"],
            name=op.f("fk_trial_outcome_model_fit_id_model_fit"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["criterion_id"],
            ["progression_criterion.id"],
            name=op.f("fk_trial_outcome_criterion_id_progression_criterion"),
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_trial_outcome")),
        sa.UniqueConstraint("model_fit_id", name=op.f("uq_trial_outcome_model_fit_id")),
    )
    with op.batch_alter_table("trial_outcome") as batch:
        batch.create_index(batch.f("ix_trial_outcome_trial_id"), ["trial_id"])
        batch.create_index(batch.f("ix_trial_outcome_criterion_id"), ["criterion_id"])

    op.create_table(
        "trial_goal",
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("text", sa.String(length=200), nullable=False),
        sa.Column("metric", sa.String(length=32), nullable=True),
        sa.Column("comparison", sa.String(length=8), nullable=True),
        sa.Column("value", sa.Float(), nullable=True),
        sa.Column("goal_set_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("self_score", sa.Integer(), nullable=True),
        sa.Column("self_comment", sa.Text(), nullable=False),
        sa.Column("self_rated_at", sa.DateTime(timezone=True), nullable=True),
        sa.CheckConstraint(
            "self_score IS NULL OR self_score BETWEEN 0 AND 3",
            name=op.f("ck_trial_goal_self_score_range"),
        ),
        sa.ForeignKeyConstraint(
            ["trial_id"],
            ["trial.id"],
            name=op.f("fk_trial_goal_trial_id_trial"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("trial_id", name=op.f("pk_trial_goal")),
    )


def downgrade() -> None:
    op.drop_table("trial_goal")
    op.drop_table("trial_outcome")
    op.drop_table("progression_criterion")
