"""Rating campaigns (issue 26): site forms, campaigns, blinded items, queues, ratings and their
revisions; and the ``rater`` role, whose accounts reach only their campaigns' queues.
Downgrading deletes the ``rater`` accounts (the old role CHECK cannot hold them) with the
campaign tables.

Revision ID: 0014
Revises: 0013
"""

import sqlalchemy as sa
from alembic import op

revision = "0014"
down_revision = "0013"
branch_labels = None
depends_on = None

OLD_ROLES = ("admin", "instructor", "trainee")
NEW_ROLES = (*OLD_ROLES, "rater")


def _enum(values: tuple[str, ...], name: str) -> sa.Enum:
    return sa.Enum(*values, name=name, native_enum=False, create_constraint=True, length=32)


def _user_fk(table: str, column: str, ondelete: str) -> sa.ForeignKeyConstraint:
    return sa.ForeignKeyConstraint(
        [column],
        ["user_account.id"],
        name=op.f(f"fk_{table}_{column}_user_account"),
        ondelete=ondelete,
    )


def _roles(old: tuple[str, ...], new: tuple[str, ...]) -> None:
    """Rewrite user_account.role's CHECK constraint (a table copy on SQLite)."""
    with op.batch_alter_table("user_account") as batch_op:
        batch_op.alter_column(
            "role", existing_type=_enum(old, "userrole"), type_=_enum(new, "userrole"),
            existing_nullable=False,
        )  # fmt: skip


def upgrade() -> None:
    _roles(OLD_ROLES, NEW_ROLES)
    op.create_table(
        "rating_form",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("key", sa.String(length=64), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=120), nullable=False),
        sa.Column("description", sa.Text(), nullable=False),
        sa.Column("items", sa.JSON(), nullable=False),
        sa.Column("created_by_id", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint("version >= 1", name=op.f("ck_rating_form_version_positive")),
        _user_fk("rating_form", "created_by_id", "SET NULL"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_rating_form")),
        sa.UniqueConstraint("key", "version", name="uq_rating_form_key_version"),
    )
    op.create_table(
        "campaign",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=120), nullable=False),
        sa.Column("form_key", sa.String(length=64), nullable=False),
        sa.Column("form_version", sa.Integer(), nullable=False),
        sa.Column("ratings_per_trial", sa.Integer(), nullable=False),
        sa.Column("seed", sa.Integer(), nullable=False),
        sa.Column("state", _enum(("open", "closed"), "campaignstate"), nullable=False),
        sa.Column("deadline", sa.DateTime(timezone=True), nullable=True),
        sa.Column("created_by_id", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("closed_at", sa.DateTime(timezone=True), nullable=True),
        sa.CheckConstraint(
            "ratings_per_trial >= 1", name=op.f("ck_campaign_ratings_per_trial_positive")
        ),
        sa.CheckConstraint("form_version >= 1", name=op.f("ck_campaign_form_version_positive")),
        _user_fk("campaign", "created_by_id", "SET NULL"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_campaign")),
    )
    op.create_table(
        "campaign_item",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("trial_id", sa.Integer(), nullable=False),
        sa.Column("alias", sa.String(length=16), nullable=False),
        sa.ForeignKeyConstraint(
            ["campaign_id"],
            ["campaign.id"],
            name=op.f("fk_campaign_item_campaign_id_campaign"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["trial_id"],
            ["trial.id"],
            name=op.f("fk_campaign_item_trial_id_trial"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_campaign_item")),
        sa.UniqueConstraint("campaign_id", "alias", name="uq_campaign_item_campaign_id_alias"),
        sa.UniqueConstraint(
            "campaign_id", "trial_id", name="uq_campaign_item_campaign_id_trial_id"
        ),
    )
    op.create_table(
        "campaign_rater",
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("user_id", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["campaign_id"],
            ["campaign.id"],
            name=op.f("fk_campaign_rater_campaign_id_campaign"),
            ondelete="CASCADE",
        ),
        _user_fk("campaign_rater", "user_id", "CASCADE"),
        sa.PrimaryKeyConstraint("campaign_id", "user_id", name=op.f("pk_campaign_rater")),
    )
    op.create_table(
        "campaign_assignment",
        sa.Column("item_id", sa.Integer(), nullable=False),
        sa.Column("rater_id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(
            ["campaign_id"],
            ["campaign.id"],
            name=op.f("fk_campaign_assignment_campaign_id_campaign"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["item_id"],
            ["campaign_item.id"],
            name=op.f("fk_campaign_assignment_item_id_campaign_item"),
            ondelete="CASCADE",
        ),
        _user_fk("campaign_assignment", "rater_id", "CASCADE"),
        sa.PrimaryKeyConstraint("item_id", "rater_id", name=op.f("pk_campaign_assignment")),
        sa.UniqueConstraint(
            "campaign_id", "rater_id", "position", name="uq_campaign_assignment_position"
        ),
    )
    op.create_table(
        "campaign_rating",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("campaign_id", sa.Integer(), nullable=False),
        sa.Column("item_id", sa.Integer(), nullable=False),
        sa.Column("rater_id", sa.Integer(), nullable=False),
        sa.Column("form_key", sa.String(length=64), nullable=False),
        sa.Column("form_version", sa.Integer(), nullable=False),
        sa.Column("scores", sa.JSON(), nullable=False),
        sa.Column("comment", sa.Text(), nullable=False),
        sa.Column("final", sa.Boolean(), nullable=False),
        sa.Column("revision", sa.Integer(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["campaign_id"],
            ["campaign.id"],
            name=op.f("fk_campaign_rating_campaign_id_campaign"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["item_id"],
            ["campaign_item.id"],
            name=op.f("fk_campaign_rating_item_id_campaign_item"),
            ondelete="CASCADE",
        ),
        _user_fk("campaign_rating", "rater_id", "CASCADE"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_campaign_rating")),
        sa.UniqueConstraint("item_id", "rater_id", name="uq_campaign_rating_item_id_rater_id"),
    )
    op.create_table(
        "campaign_rating_revision",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("rating_id", sa.Integer(), nullable=False),
        sa.Column("revision", sa.Integer(), nullable=False),
        sa.Column("scores", sa.JSON(), nullable=False),
        sa.Column("comment", sa.Text(), nullable=False),
        sa.Column("reason", sa.Text(), nullable=False),
        sa.Column("saved_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["rating_id"],
            ["campaign_rating.id"],
            name=op.f("fk_campaign_rating_revision_rating_id_campaign_rating"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_campaign_rating_revision")),
        sa.UniqueConstraint("rating_id", "revision", name="uq_campaign_rating_revision_revision"),
    )


def downgrade() -> None:
    op.drop_table("campaign_rating_revision")
    op.drop_table("campaign_rating")
    op.drop_table("campaign_assignment")
    op.drop_table("campaign_rater")
    op.drop_table("campaign_item")
    op.drop_table("campaign")
    op.drop_table("rating_form")
    op.execute("DELETE FROM user_account WHERE role = 'rater'")
    _roles(NEW_ROLES, OLD_ROLES)
