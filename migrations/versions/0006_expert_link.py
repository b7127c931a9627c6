"""Expert links and scales: the account that rates as an expert, and each expert's 0..max scale.

Existing experts whose ratings carry a raw score (expert B of the shipped cohort, 0-5) get that
raw scale's top; the others keep 0-3.

Revision ID: 0006
Revises: 0005
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("expert", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("scale_max", sa.Integer(), server_default="3", nullable=False)
        )
    op.execute(
        "UPDATE expert SET scale_max = (SELECT CAST(MAX(rating.raw_scale_max) AS INTEGER) "
        "FROM rating WHERE rating.expert_id = expert.id) "
        "WHERE EXISTS (SELECT 1 FROM rating WHERE rating.expert_id = expert.id "
        "AND rating.raw_scale_max IS NOT NULL)"
    )
    op.create_table(
        "expert_link",
        sa.Column("expert_id", sa.Integer(), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=False),
        sa.Column("linked_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["expert_id"],
            ["expert.id"],
            name=op.f("fk_expert_link_expert_id_expert"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["user_id"],
            ["user_account.id"],
            name=op.f("fk_expert_link_user_id_user_account"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("expert_id", name=op.f("pk_expert_link")),
        sa.UniqueConstraint("user_id", name=op.f("uq_expert_link_user_id")),
    )


def downgrade() -> None:
    op.drop_table("expert_link")
    with op.batch_alter_table("expert", schema=None) as batch_op:
        batch_op.drop_column("scale_max")
