"""The catalogue's families (all their SQL): the last discovery run, its families
and their members, written by ``bmsdb discover`` (and by ingest and rm keeping
them up to date) and read by ``bmsdb families``, the families page and the clip
page."""
from __future__ import annotations

from datetime import datetime, timezone

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session, selectinload

from .models import Clip, DiscoveryRun, Family, FamilyMember


def last_run(session: Session) -> DiscoveryRun | None:
    return session.scalars(select(DiscoveryRun).order_by(DiscoveryRun.id.desc()).limit(1)).first()


def replace_families(session: Session, parameters: dict, figures: dict, families: list[dict]) -> int:
    """Replace every run and family by these (the caller commits). ``families``:
    [{"length_s", "members": [{"clip_id", "start", "end", "relation", "tempo",
    "distance_deg"}]}]. Returns the new run's id."""
    session.execute(delete(FamilyMember))
    session.execute(delete(Family))
    session.execute(delete(DiscoveryRun))
    run = DiscoveryRun(parameters=parameters, figures=figures,
                       created_at=datetime.now(timezone.utc))
    session.add(run)
    session.flush()
    for fam in families:
        members = fam["members"]
        row = Family(run_id=run.id, size=len(members), length_s=float(fam["length_s"]),
                     relations=sorted({m["relation"] for m in members}))
        row.members = [FamilyMember(clip_id=int(m["clip_id"]), position=k, start_frame=int(m["start"]),
                                    end_frame=int(m["end"]), relation=m["relation"],
                                    tempo=float(m["tempo"]), distance_deg=float(m["distance_deg"]))
                       for k, m in enumerate(members)]
        session.add(row)
    session.flush()
    return run.id


def _member_dict(member: FamilyMember, clip: Clip) -> dict:
    return {"clip": clip.name, "start": member.start_frame, "end": member.end_frame,
            "start_s": round(member.start_frame / clip.fps, 3),
            "end_s": round(member.end_frame / clip.fps, 3), "relation": member.relation,
            "tempo": round(member.tempo, 4), "distance_deg": round(member.distance_deg, 3)}


def _clips_of(session: Session, families) -> dict[int, Clip]:
    ids = {m.clip_id for f in families for m in f.members}
    return {c.id: c for c in session.scalars(select(Clip).where(Clip.id.in_(ids)))}


def family_dict(session: Session, family: Family, clips: dict | None = None) -> dict:
    clips = clips if clips is not None else _clips_of(session, [family])
    return {"id": family.id, "size": family.size, "length_s": round(family.length_s, 3),
            "relations": family.relations,
            "members": [_member_dict(m, clips[m.clip_id]) for m in family.members]}


def list_families(session: Session, min_members: int = 2, relation: str | None = None,
                  clip: str | None = None) -> list[dict]:
    """Families with at least ``min_members``, having a member of ``relation`` (to
    the first), having a member in ``clip``; biggest first."""
    query = select(Family).options(selectinload(Family.members)).where(Family.size >= min_members)
    if relation is not None:
        query = query.where(Family.id.in_(select(FamilyMember.family_id)
                                          .where(FamilyMember.relation == relation)))
    if clip is not None:
        query = query.where(Family.id.in_(select(FamilyMember.family_id).join(
            Clip, Clip.id == FamilyMember.clip_id).where(Clip.name == clip)))
    query = query.order_by(Family.size.desc(), Family.length_s.desc(), Family.id)
    families = list(session.scalars(query))
    clips = _clips_of(session, families)       # one query for every member's clip
    return [family_dict(session, f, clips) for f in families]


def get_family(session: Session, family_id: int) -> dict | None:
    family = session.scalars(select(Family).options(selectinload(Family.members))
                             .where(Family.id == family_id)).first()
    return None if family is None else family_dict(session, family)


def family_count(session: Session) -> int:
    return int(session.scalar(select(func.count()).select_from(Family)) or 0)
