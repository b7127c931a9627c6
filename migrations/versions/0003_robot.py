"""robot studies with their observations, and DMP demonstrations (issues 6 and 7)

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13 07:24:42.418163
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "robot_demonstration",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=120), nullable=False),
        sa.Column("source", sa.String(length=16), nullable=False),
        sa.Column("owner_id", sa.Integer(), nullable=True),
        sa.Column("n_samples", sa.Integer(), nullable=False),
        sa.Column("duration_s", sa.Float(), nullable=False),
        sa.Column("samples", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["owner_id"],
            ["user_account.id"],
            name=op.f("fk_robot_demonstration_owner_id_user_account"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_robot_demonstration")),
    )
    with op.batch_alter_table("robot_demonstration", schema=None) as batch_op:
        batch_op.create_index(
            batch_op.f("ix_robot_demonstration_owner_id"), ["owner_id"], unique=False
        )

    op.create_table(
        "robot_study",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=120), nullable=False),
        sa.Column(
            "mode",
            sa.Enum(
                "simulated",
                "robot",
                name="studymode",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column(
            "status",
            sa.Enum(
                "active",
                "complete",
                name="studystatus",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("objective", sa.String(length=16), nullable=False),
        sa.Column("target", sa.String(length=64), nullable=False),
        sa.Column("objective_spec", sa.JSON(), nullable=False),
        sa.Column("settings", sa.JSON(), nullable=False),
        sa.Column("state", sa.JSON(), nullable=False),
        sa.Column("seed", sa.Integer(), nullable=False),
        sa.Column("owner_id", sa.Integer(), nullable=True),
        sa.Column("subject_id", sa.Integer(), nullable=True),
        sa.Column("reference_model_id", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["owner_id"],
            ["user_account.id"],
            name=op.f("fk_robot_study_owner_id_user_account"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["reference_model_id"],
            ["reference_model.id"],
            name=op.f("fk_robot_study_reference_model_id_reference_model"),
            ondelete="RESTRICT",
        ),
        sa.ForeignKeyConstraint(
            ["subject_id"],
            ["subject.id"],
            name=op.f("fk_robot_study_subject_id_subject"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_robot_study")),
    )
    with op.batch_alter_table("robot_study", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_robot_study_owner_id"), ["owner_id"], unique=False)

    op.create_table(
        "robot_observation",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("study_id", sa.Integer(), nullable=False),
        sa.Column("iteration", sa.Integer(), nullable=False),
        sa.Column("rho", sa.Float(), nullable=False),
        sa.Column("value", sa.Float(), nullable=False),
        sa.Column("source", sa.String(length=16), nullable=False),
        sa.Column("simulated", sa.Boolean(), nullable=False),
        sa.Column("unit", sa.String(length=16), nullable=True),
        sa.Column("reference_force_n", sa.Float(), nullable=True),
        sa.Column("sample_rate_hz", sa.Float(), nullable=True),
        sa.Column("profiles", sa.JSON(), nullable=True),
        sa.Column("coordinates", sa.JSON(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["study_id"],
            ["robot_study.id"],
            name=op.f("fk_robot_observation_study_id_robot_study"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_robot_observation")),
        sa.UniqueConstraint("study_id", "iteration", name=op.f("uq_robot_observation_study_id")),
    )


def downgrade() -> None:
    op.drop_table("robot_observation")
    with op.batch_alter_table("robot_study", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_robot_study_owner_id"))

    op.drop_table("robot_study")
    with op.batch_alter_table("robot_demonstration", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_robot_demonstration_owner_id"))

    op.drop_table("robot_demonstration")
