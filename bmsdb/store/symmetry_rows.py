"""The catalogue's symmetry rows: one per gait clip, written by ingest and read by
``ls --sort symmetry``, ``bmsdb symmetry --archive`` and the clip page (all their SQL)."""
from __future__ import annotations

from sqlalchemy import delete, insert, select
from sqlalchemy.orm import Session

from .models import Clip, SymmetryFigures


def _legs(document: dict) -> float | None:
    return next((p["symmetry"] for p in document.get("parts", []) if p["part"] == "legs"), None)


def store_symmetry(session: Session, clip_id: int, document: dict | None,
                   new: bool = False) -> None:
    """Replace a clip's symmetry row (the caller commits); None (no gait) removes it.
    ``new``: the clip's row was just added, so there is nothing to replace."""
    if not new:
        session.execute(delete(SymmetryFigures).where(SymmetryFigures.clip_id == clip_id))
    store_new_symmetry(session, [(clip_id, document)])


def store_new_symmetry(session: Session, clips) -> None:
    """The symmetry rows of clips just added, ``[(clip id, document or None)]``, in
    one insert."""
    rows = [{"clip_id": clip_id, "symmetry": _legs(doc), "document": doc}
            for clip_id, doc in clips if doc is not None]
    if rows:
        session.execute(insert(SymmetryFigures), rows)


def stored_symmetry(session: Session, names=None) -> dict[str, dict]:
    """{clip name: symmetry document} of the gait clips (of ``names``, or all)."""
    query = select(Clip.name, SymmetryFigures.document).join(
        SymmetryFigures, SymmetryFigures.clip_id == Clip.id)
    if names is not None:
        query = query.where(Clip.name.in_(list(names)))
    return {name: doc for name, doc in session.execute(query)}
