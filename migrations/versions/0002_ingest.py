"""ingest streams and their gaps (live ingest, issue 4)

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13 07:16:53.357196
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "ingest_stream",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("stream_id", sa.String(length=64), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=True),
        sa.Column(
            "source",
            sa.Enum(
                "serial",
                "bridge",
                name="ingestsource",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column(
            "state",
            sa.Enum(
                "running",
                "stopped",
                "complete",
                "failed",
                name="ingeststate",
                native_enum=False,
                create_constraint=True,
                length=32,
            ),
            nullable=False,
        ),
        sa.Column("port", sa.String(length=255), nullable=True),
        sa.Column("protocol", sa.String(length=16), nullable=True),
        sa.Column("device_serial", sa.String(length=64), nullable=True),
        sa.Column("firmware_version", sa.String(length=32), nullable=True),
        sa.Column("calibration_id", sa.Integer(), nullable=True),
        sa.Column("sensitivity_counts_per_n", sa.Float(), nullable=False),
        sa.Column("offset_counts", sa.Float(), nullable=False),
        sa.Column("nominal_calibration", sa.Boolean(), nullable=False),
        sa.Column("incision_offset", sa.Integer(), nullable=False),
        sa.Column("settings", sa.JSON(), nullable=False),
        sa.Column("samples", sa.Integer(), nullable=False),
        sa.Column("last_seq", sa.Integer(), nullable=True),
        sa.Column("processed_seq", sa.Integer(), nullable=True),
        sa.Column("dropped_samples", sa.Integer(), nullable=False),
        sa.Column("crc_errors", sa.Integer(), nullable=False),
        sa.Column("malformed", sa.Integer(), nullable=False),
        sa.Column("garbage_bytes", sa.Integer(), nullable=False),
        sa.Column("reconnects", sa.Integer(), nullable=False),
        sa.Column("incisions", sa.Integer(), nullable=False),
        sa.Column("warnings", sa.JSON(), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("ended_at", sa.DateTime(timezone=True), nullable=True),
        sa.ForeignKeyConstraint(
            ["calibration_id"],
            ["calibration.id"],
            name=op.f("fk_ingest_stream_calibration_id_calibration"),
            ondelete="SET NULL",
        ),
        sa.ForeignKeyConstraint(
            ["trial_id"],
            ["trial.id"],
            name=op.f("fk_ingest_stream_trial_id_trial"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["user_id"],
            ["user_account.id"],
            name=op.f("fk_ingest_stream_user_id_user_account"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_ingest_stream")),
        sa.UniqueConstraint("stream_id", name=op.f("uq_ingest_stream_stream_id")),
    )
    with op.batch_alter_table("ingest_stream", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_ingest_stream_trial_id"), ["trial_id"], unique=False)

    op.create_table(
        "ingest_gap",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("stream_pk", sa.Integer(), nullable=False),
        sa.Column("first_missing", sa.Integer(), nullable=False),
        sa.Column("count", sa.Integer(), nullable=False),
        sa.Column("reason", sa.String(length=32), nullable=False),
        sa.Column("estimated", sa.Boolean(), nullable=False),
        sa.Column("recorded_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["stream_pk"],
            ["ingest_stream.id"],
            name=op.f("fk_ingest_gap_stream_pk_ingest_stream"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_ingest_gap")),
        sa.UniqueConstraint("stream_pk", "first_missing", name=op.f("uq_ingest_gap_stream_pk")),
    )


def downgrade() -> None:
    op.drop_table("ingest_gap")
    with op.batch_alter_table("ingest_stream", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_ingest_stream_trial_id"))

    op.drop_table("ingest_stream")
