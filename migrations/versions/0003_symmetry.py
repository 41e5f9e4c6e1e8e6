"""The symmetry figures of gait clips (bmsdb.symmetry), one row per clip.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-18
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "symmetry",
        sa.Column("clip_id", sa.Integer(), nullable=False),
        sa.Column("symmetry", sa.Float(), nullable=True),
        sa.Column("document", sa.JSON().with_variant(postgresql.JSONB(), "postgresql"),
                  nullable=False),
        sa.ForeignKeyConstraint(["clip_id"], ["clips.id"], ondelete="CASCADE",
                                name=op.f("fk_symmetry_clip_id_clips")),
        sa.PrimaryKeyConstraint("clip_id", name=op.f("pk_symmetry")))


def downgrade() -> None:
    op.drop_table("symmetry")
