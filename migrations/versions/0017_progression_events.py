"""Progression events: a trainee reaching proficiency or relapsing under a criterion version,
stored once per subject, kind and version (issue 24 item 1, issue 27 item 1's statements).

Trainees already proficient or relapsed before this revision get their events when their next
outcome is stored or the next criterion version is set.

Revision ID: 0017
Revises: 0016
"""

import sqlalchemy as sa
from alembic import op

revision = "0017"
down_revision = "0016"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "progression_event",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("subject_id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("criterion_id", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("number", sa.Integer(), nullable=False),
        sa.Column("cause", sa.String(length=16), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint(
            "kind IN ('proficient', 'relapse')", name=op.f("ck_progression_event_kind_values")
        ),
        sa.CheckConstraint(
            "cause IN ('outcome', 'criterion')", name=op.f("ck_progression_event_cause_values")
        ),
        sa.ForeignKeyConstraint(
            ["subject_id"],
            ["subject.id"],
            name=op.f("fk_progression_event_subject_id_subject"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["trial_id"],
            ["trial.id"],
            name=op.f("fk_progression_event_trial_id_trial"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["criterion_id"],
            ["progression_criterion.id"],
            name=op.f("fk_progression_event_criterion_id_progression_criterion"),
            ondelete="RESTRICT",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_progression_event")),
        sa.UniqueConstraint(
            "subject_id", "criterion_id", "kind", name=op.f("uq_progression_event_subject_id")
        ),
    )
    with op.batch_alter_table("progression_event", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_progression_event_subject_id"), ["subject_id"], unique=False
        )
        batch_op.create_index(
            batch_op.f("ix_progression_event_trial_id"), ["trial_id"], unique=False
        )
        batch_op.create_index(
            batch_op.f("ix_progression_event_criterion_id"), ["criterion_id"], unique=False
        )


def downgrade() -> None:
    with op.batch_alter_table("progression_event", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_progression_event_criterion_id"))
        batch_op.drop_index(batch_op.f("ix_progression_event_trial_id"))
        batch_op.drop_index(batch_op.f("ix_progression_event_subject_id"))
    op.drop_table("progression_event")
