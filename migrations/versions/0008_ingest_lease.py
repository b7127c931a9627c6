"""Ingest leases: which server process analyses a bridge stream, until when (issue 13 item 4).

Revision ID: 0008
Revises: 0007
"""

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "ingest_lease",
        sa.Column("stream_pk", sa.Integer(), nullable=False),
        sa.Column("owner", sa.String(length=64), nullable=True),
        sa.Column("expires_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("takeovers", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["stream_pk"],
            ["ingest_stream.id"],
            name=op.f("fk_ingest_lease_stream_pk_ingest_stream"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("stream_pk", name=op.f("pk_ingest_lease")),
    )
    # every stream stored before this revision gets its (free) lease row
    op.execute("INSERT INTO ingest_lease (stream_pk, takeovers) SELECT id, 0 FROM ingest_stream")


def downgrade() -> None:
    op.drop_table("ingest_lease")
