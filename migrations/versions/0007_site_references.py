"""Site reference versions: each version's name, provenance and builder; re-analysis batches.

Before this revision the only reference ever stored was the shipped cohort's, so existing rows
are named as such.

Revision ID: 0007
Revises: 0006
"""

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None

SHIPPED_NAME = "Shipped reference (Straizys 2022)"


def upgrade() -> None:
    with op.batch_alter_table("reference_model", schema=None) as batch_op:
        batch_op.add_column(
            sa.Column("name", sa.String(length=120), nullable=False, server_default="")
        )
        batch_op.add_column(sa.Column("provenance", sa.JSON(), nullable=False, server_default="{}"))
        batch_op.add_column(sa.Column("built_by_id", sa.Integer(), nullable=True))
        batch_op.create_foreign_key(
            batch_op.f("fk_reference_model_built_by_id_user_account"),
            "user_account",
            ["built_by_id"],
            ["id"],
            ondelete="SET NULL",
        )
    reference = sa.table(
        "reference_model", sa.column("name", sa.String), sa.column("provenance", sa.JSON)
    )
    op.execute(reference.update().values(name=SHIPPED_NAME, provenance={"source": "shipped"}))

    op.create_table(
        "reference_reanalysis",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("reference_model_id", sa.Integer(), nullable=False),
        sa.Column("requested_by_id", sa.Integer(), nullable=True),
        sa.Column("job_id", sa.Integer(), nullable=True),
        sa.Column(
            "state",
            sa.Enum(
                "running",
                "complete",
                "failed",
                name="reanalysisstate",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("n_trials", sa.Integer(), nullable=False),
        sa.Column("n_reanalysed", sa.Integer(), nullable=False),
        sa.Column("n_failed", sa.Integer(), nullable=False),
        sa.Column("failures", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(
            ["reference_model_id"],
            ["reference_model.id"],
            name=op.f("fk_reference_reanalysis_reference_model_id_reference_model"),
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["requested_by_id"],
            ["user_account.id"],
            name=op.f("fk_reference_reanalysis_requested_by_id_user_account"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["job_id"],
            ["job.id"],
            name=op.f("fk_reference_reanalysis_job_id_job"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_reference_reanalysis")),
    )
    with op.batch_alter_table("reference_reanalysis", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_reference_reanalysis_reference_model_id"),
            ["reference_model_id"],
            unique=False,
        )


def downgrade() -> None:
    with op.batch_alter_table("reference_reanalysis", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_reference_reanalysis_reference_model_id"))
    op.drop_table("reference_reanalysis")
    with op.batch_alter_table("reference_model", schema=None) as batch_op:
        batch_op.drop_constraint(
            batch_op.f("fk_reference_model_built_by_id_user_account"), type_="foreignkey"
        )
        batch_op.drop_column("built_by_id")
        batch_op.drop_column("provenance")
        batch_op.drop_column("name")
