"""Placeholder in the chain for security, sessions and trial lifecycle (issues 10, 11); filled in by that work.

Revision ID: 0005
Revises: 0004
"""

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    pass


def downgrade() -> None:
    pass
