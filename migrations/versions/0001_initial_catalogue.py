"""The first catalogue: subjects, skeletons, clips, and the tables later issues fill
(segments, motif labels, descriptors, index state).

Revision ID: 0001
Revises:
Create Date: 2026-12-14
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None

# Written out here rather than imported from the models: a migration must keep
# meaning what it meant when it was written.
JSON_DOCUMENT = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")
ID64 = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
SHA256 = sa.String(length=64)
STABLE_IDS = {"sqlite_autoincrement": True}  # ids are never reused (faiss ids)


def upgrade() -> None:
    op.create_table(
        "archive_info",
        sa.Column("key", sa.String(length=64), nullable=False),
        sa.Column("value", sa.Text(), nullable=False),
        sa.PrimaryKeyConstraint("key", name=op.f("pk_archive_info")))
    op.create_table(
        "subjects",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=255), nullable=False),
        sa.Column("description", sa.Text(), nullable=True),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_subjects")),
        sa.UniqueConstraint("name", name=op.f("uq_subjects_name")),
        **STABLE_IDS)
    op.create_table(
        "skeletons",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=255), nullable=False),
        sa.Column("content_sha256", SHA256, nullable=False),
        sa.Column("asf_text", sa.Text(), nullable=False),
        sa.Column("bone_names", JSON_DOCUMENT, nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_skeletons")),
        sa.UniqueConstraint("content_sha256", name=op.f("uq_skeletons_content_sha256")),
        **STABLE_IDS)
    op.create_table(
        "clips",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=255), nullable=False),
        sa.Column("content_sha256", SHA256, nullable=False),
        sa.Column("payload_sha256", SHA256, nullable=False),
        sa.Column("fps", sa.Float(), nullable=False),
        sa.Column("frames", sa.Integer(), nullable=False),
        sa.Column("duration", sa.Float(), nullable=False),
        sa.Column("source_path", sa.Text(), nullable=True),
        sa.Column("h5_path", sa.String(length=1024), nullable=False),
        sa.Column("subject_id", sa.Integer(), nullable=True),
        sa.Column("skeleton_id", sa.Integer(), nullable=False),
        sa.Column("metadata", JSON_DOCUMENT, nullable=False),
        sa.Column("ingested_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint("fps > 0", name=op.f("ck_clips_fps_positive")),
        sa.CheckConstraint("frames > 0", name=op.f("ck_clips_frames_positive")),
        sa.ForeignKeyConstraint(["skeleton_id"], ["skeletons.id"],
                                name=op.f("fk_clips_skeleton_id_skeletons")),
        sa.ForeignKeyConstraint(["subject_id"], ["subjects.id"],
                                name=op.f("fk_clips_subject_id_subjects"), ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_clips")),
        sa.UniqueConstraint("h5_path", name=op.f("uq_clips_h5_path")),
        sa.UniqueConstraint("name", name=op.f("uq_clips_name")),
        **STABLE_IDS)
    op.create_index(op.f("ix_clips_content_sha256"), "clips", ["content_sha256"])
    op.create_index(op.f("ix_clips_skeleton_id"), "clips", ["skeleton_id"])
    op.create_index(op.f("ix_clips_subject_id"), "clips", ["subject_id"])
    op.create_table(
        "segments",
        sa.Column("id", ID64, nullable=False),
        sa.Column("clip_id", sa.Integer(), nullable=False),
        sa.Column("start_frame", sa.Integer(), nullable=False),
        sa.Column("end_frame", sa.Integer(), nullable=False),
        sa.CheckConstraint("end_frame > start_frame", name=op.f("ck_segments_nonempty")),
        sa.ForeignKeyConstraint(["clip_id"], ["clips.id"],
                                name=op.f("fk_segments_clip_id_clips"), ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_segments")),
        **STABLE_IDS)
    op.create_index(op.f("ix_segments_clip_id"), "segments", ["clip_id"])
    op.create_table(
        "motif_labels",
        sa.Column("id", ID64, nullable=False),
        sa.Column("clip_id", sa.Integer(), nullable=False),
        sa.Column("segment_id", ID64, nullable=True),
        sa.Column("motif", sa.String(length=64), nullable=False),
        sa.Column("start_frame", sa.Integer(), nullable=False),
        sa.Column("end_frame", sa.Integer(), nullable=False),
        sa.Column("score", sa.Float(), nullable=True),
        sa.Column("partner_start", sa.Integer(), nullable=True),
        sa.Column("partner_end", sa.Integer(), nullable=True),
        sa.Column("period", sa.Float(), nullable=True),
        sa.CheckConstraint("end_frame > start_frame", name=op.f("ck_motif_labels_nonempty")),
        sa.ForeignKeyConstraint(["clip_id"], ["clips.id"],
                                name=op.f("fk_motif_labels_clip_id_clips"), ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["segment_id"], ["segments.id"],
                                name=op.f("fk_motif_labels_segment_id_segments"),
                                ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_motif_labels")),
        **STABLE_IDS)
    op.create_index(op.f("ix_motif_labels_clip_id"), "motif_labels", ["clip_id"])
    op.create_index(op.f("ix_motif_labels_motif"), "motif_labels", ["motif"])
    op.create_index(op.f("ix_motif_labels_segment_id"), "motif_labels", ["segment_id"])
    op.create_table(
        "descriptors",
        sa.Column("id", ID64, nullable=False),
        sa.Column("clip_id", sa.Integer(), nullable=False),
        sa.Column("segment_id", ID64, nullable=True),
        sa.Column("kind", sa.String(length=64), nullable=False),
        sa.Column("vector", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["clip_id"], ["clips.id"],
                                name=op.f("fk_descriptors_clip_id_clips"), ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["segment_id"], ["segments.id"],
                                name=op.f("fk_descriptors_segment_id_segments"),
                                ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_descriptors")),
        **STABLE_IDS)
    op.create_index(op.f("ix_descriptors_clip_id"), "descriptors", ["clip_id"])
    op.create_index(op.f("ix_descriptors_kind"), "descriptors", ["kind"])
    op.create_index(op.f("ix_descriptors_segment_id"), "descriptors", ["segment_id"])
    op.create_table(
        "index_state",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("factory", sa.String(length=255), nullable=False),
        sa.Column("ntotal", sa.BigInteger(), nullable=False),
        sa.Column("built_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("catalogue_checksum", SHA256, nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_index_state")),
        sa.UniqueConstraint("name", name=op.f("uq_index_state_name")),
        **STABLE_IDS)


def downgrade() -> None:
    # Children first; dropping a table drops its indexes.
    for table in ("index_state", "descriptors", "motif_labels", "segments", "clips",
                  "skeletons", "subjects", "archive_info"):
        op.drop_table(table)
