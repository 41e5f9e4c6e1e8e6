"""Families of recurring phrases (bmsdb discover): the last run's parameters, its
families and their members.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-17
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

JSON = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")


def upgrade() -> None:
    op.create_table(
        "discovery_runs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("parameters", JSON, nullable=False),
        sa.Column("figures", JSON, nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_discovery_runs")))
    op.create_table(
        "families",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("size", sa.Integer(), nullable=False),
        sa.Column("length_s", sa.Float(), nullable=False),
        sa.Column("relations", JSON, nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["discovery_runs.id"], ondelete="CASCADE",
                                name=op.f("fk_families_run_id_discovery_runs")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_families")))
    op.create_index(op.f("ix_families_run_id"), "families", ["run_id"])
    op.create_table(
        "family_members",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("family_id", sa.Integer(), nullable=False),
        sa.Column("clip_id", sa.Integer(), nullable=False),
        sa.Column("position", sa.Integer(), nullable=False),
        sa.Column("start_frame", sa.Integer(), nullable=False),
        sa.Column("end_frame", sa.Integer(), nullable=False),
        sa.Column("relation", sa.String(length=32), nullable=False),
        sa.Column("tempo", sa.Float(), nullable=False),
        sa.Column("distance_deg", sa.Float(), nullable=False),
        sa.ForeignKeyConstraint(["family_id"], ["families.id"], ondelete="CASCADE",
                                name=op.f("fk_family_members_family_id_families")),
        sa.ForeignKeyConstraint(["clip_id"], ["clips.id"], ondelete="CASCADE",
                                name=op.f("fk_family_members_clip_id_clips")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_family_members")))
    for column in ("family_id", "clip_id", "relation"):
        op.create_index(op.f(f"ix_family_members_{column}"), "family_members", [column])


def downgrade() -> None:
    op.drop_table("family_members")
    op.drop_table("families")
    op.drop_table("discovery_runs")
