"""Any source format: skeletons and clips say which format and rig they came
from; the index_state table, which nothing ever read or wrote, goes (the index
records its own state beside its files).

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-17
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("skeletons") as batch:
        batch.add_column(sa.Column("format", sa.String(length=16), nullable=False,
                                   server_default="asf"))
        batch.add_column(sa.Column("rig", sa.String(length=255), nullable=False,
                                   server_default=""))
    with op.batch_alter_table("clips") as batch:
        batch.add_column(sa.Column("format", sa.String(length=16), nullable=False,
                                   server_default="amc"))
        batch.create_index(batch.f("ix_clips_format"), ["format"])
    op.drop_table("index_state")


def downgrade() -> None:
    op.create_table(
        "index_state",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("factory", sa.String(length=255), nullable=False),
        sa.Column("ntotal", sa.BigInteger(), nullable=False),
        sa.Column("built_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("catalogue_checksum", sa.String(length=64), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_index_state")),
        sa.UniqueConstraint("name", name=op.f("uq_index_state_name")),
        sqlite_autoincrement=True)
    with op.batch_alter_table("clips") as batch:
        batch.drop_index(batch.f("ix_clips_format"))
        batch.drop_column("format")
    with op.batch_alter_table("skeletons") as batch:
        batch.drop_column("rig")
        batch.drop_column("format")
