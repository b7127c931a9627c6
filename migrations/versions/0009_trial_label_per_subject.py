"""Trial labels unique per subject, no longer site-wide (issue 21 row 6).

A site-wide unique label answered a trainee's clash with another subject's trial (an existence
oracle); within the subject, a clash can only be with a trial the caller may see. Every label
stored before this revision was site-unique, so the new constraint holds for the existing rows.

Revision ID: 0009
Revises: 0008
"""

from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("trial", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("uq_trial_label"), type_="unique")
        batch_op.create_unique_constraint("uq_trial_subject_id_label", ["subject_id", "label"])


def downgrade() -> None:
    with op.batch_alter_table("trial", schema=None) as batch_op:
        batch_op.drop_constraint("uq_trial_subject_id_label", type_="unique")
        batch_op.create_unique_constraint(batch_op.f("uq_trial_label"), ["label"])
