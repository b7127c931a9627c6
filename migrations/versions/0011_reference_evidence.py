"""The evidence kept with each reference version: the pre-specified predictor judged on
leave-subject-out folds with permutation p-values (Holm), CV+ intervals and the raters'
yardstick, computed by a job after the version is stored (NULL until it finishes).

Revision ID: 0011
Revises: 0010
"""

import sqlalchemy as sa
from alembic import op

revision = "0011"
down_revision = "0010"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("reference_model", schema=None) as batch_op:
        batch_op.add_column(sa.Column("evidence", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("reference_model", schema=None) as batch_op:
        batch_op.drop_column("evidence")
