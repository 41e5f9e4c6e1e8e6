"""Families: recurrences chained into the phrases that recur, each phrase with its
copies (pure; the match table of :mod:`bmsdb.recurrence` in, families out).

The rules, in order (the result depends only on the match table, never on how
it was computed or split):

1. Seeds are windows with matches, best match first (ties: clip, then row).
   A seed whose window touches a phrase of an earlier family is passed over.
2. A family grows from its seed breadth first: every match of a member's
   window joins, unless its rows overlap a member of this family in the same
   clip or a phrase of an earlier family. A member's relation and tempo are
   those to the seed (relations compose as the exclusive or of their codes,
   tempos multiply); chaining is what lets a copy that drifted from the seed in
   via a copy between them.
3. A seed with no member left is no family.
4. The family's phrase grows: the seed's rows are extended one row at a time,
   at the end while it can, then at the start, every member following along its
   alignment to the seed, while the window at the growing edge still matches
   for every member (within the limit, or within its distance before growing
   when chaining brought it in further) and no two members of the family
   overlap, nor a phrase of an earlier family; then rows at either end where
   the members are on average further than the limit are trimmed. So a planted
   phrase comes out whole, and no further, and a walk's strides come out one
   stride each.
5. Each member's distance is its mean paper distance to the seed's phrase along
   that alignment.

Rows are the rows the matches count (the pose index's rows at
:data:`bmsdb.poses.ANALYSIS_FPS`, or every step-th of them, then
:func:`refine_families` sets the members at the full rate); a member's rows are
[start, end) with ``end`` exclusive.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .kinematics import mirror_states
from .recurrence import RELATION_TABLE, compose_relations

#: a phrase grows to at most this many times the window
MAX_GROWTH = 20


@dataclass
class MatchTable:
    """All matches of an archive: parallel arrays, one row per match of the
    window at (query clip, window row) at (place clip, place row)."""

    query_clip: np.ndarray
    window_row: np.ndarray
    place_clip: np.ndarray
    place_row: np.ndarray
    span: np.ndarray
    relation: np.ndarray
    tempo: np.ndarray
    distance: np.ndarray

    FIELDS = ("query_clip", "window_row", "place_clip", "place_row", "span", "relation",
              "tempo", "distance")

    @classmethod
    def empty(cls) -> "MatchTable":
        z = np.zeros(0, np.int64)
        return cls(z, z, z, z, z, z, np.zeros(0), np.zeros(0))

    @classmethod
    def concat(cls, tables) -> "MatchTable":
        """The tables' rows in the canonical order. Tables already in it whose rows
        do not interleave (blocks of distinct query clips, each sorted) are only
        laid end to end, in the order of their first rows: the serial sort of the
        whole table (13 s for 4.3 M matches on a loaded core) is then not needed."""
        tables = [t for t in tables if len(t)]
        if not tables:
            return cls.empty()
        if len(tables) > 1:
            firsts = [tuple(k[0] for k in t._order_keys()) for t in tables]
            tables = [tables[k] for k in sorted(range(len(tables)), key=lambda k: firsts[k])]
        return cls(*(np.concatenate([getattr(t, f) for t in tables]) for f in cls.FIELDS)).sorted()

    def __len__(self) -> int:
        return int(self.query_clip.size)

    def _order_keys(self) -> tuple[np.ndarray, ...]:
        """The keys of the canonical order, most significant first: (query clip,
        window row), distance to 12 decimals, (place clip, place row, relation).
        The integer ones are packed in one int64 each where they fit (clip ids
        below 2**29, rows below 2**32, relation codes 0-3), which orders as the
        six keys do and sorts in half the time; else the six keys."""
        d = np.round(self.distance, 12)
        ints = (self.query_clip, self.window_row, self.place_clip, self.place_row, self.relation)
        if self.query_clip.size == 0 or (
                min(int(a.min()) for a in ints) >= 0 and int(self.relation.max()) < 4
                and int(max(self.query_clip.max(), self.place_clip.max())) < (1 << 29)
                and int(max(self.window_row.max(), self.place_row.max())) < (1 << 32)):
            return ((self.query_clip << 32) | self.window_row, d,
                    (self.place_clip << 34) | (self.place_row << 2) | self.relation)
        return self.query_clip, self.window_row, d, self.place_clip, self.place_row, self.relation

    def is_sorted(self) -> bool:
        """Whether the rows are in the canonical order (one pass, no sort)."""
        if len(self) < 2:
            return True
        ok = np.ones(len(self) - 1, bool)       # rows equal in every key are in order
        for key in reversed(self._order_keys()):
            later, earlier = key[1:], key[:-1]
            ok = (later > earlier) | ((later == earlier) & ok)
        return bool(ok.all())

    def sorted(self) -> "MatchTable":
        """In the one canonical order: window, then distance, then place (itself
        when it is in that order already)."""
        if self.is_sorted():
            return self
        return self.take(np.lexsort(self._order_keys()[::-1]))

    def take(self, rows) -> "MatchTable":
        return MatchTable(*(getattr(self, f)[rows] for f in self.FIELDS))

    def without_clips(self, clip_ids) -> "MatchTable":
        ids = np.asarray(list(clip_ids), dtype=np.int64)
        keep = ~(np.isin(self.query_clip, ids) | np.isin(self.place_clip, ids))
        return self.take(np.flatnonzero(keep))

    def as_arrays(self) -> dict[str, np.ndarray]:
        return {f: getattr(self, f) for f in self.FIELDS}


@dataclass
class Member:
    clip: int
    start: int             # first analysis row
    end: int               # one past the last
    relation: int          # code, to the seed
    tempo: float           # this copy is ``tempo`` times as fast as the seed
    distance: float        # mean paper distance to the seed's phrase
    anchor: float = 0.0    # the row aligned with the seed's first row


@dataclass
class Family:
    members: list[Member] = field(default_factory=list)

    @property
    def seed(self) -> Member:
        return self.members[0]


def _rows(member: Member, offsets: np.ndarray) -> np.ndarray:
    """The member's rows aligned with seed rows seed.start + offsets."""
    step = offsets / member.tempo
    x = member.anchor - step if RELATION_TABLE[member.relation].reversed else member.anchor + step
    return np.rint(x).astype(np.int64)


class _Grower:
    """A family's phrase, grown row by row: each member's similarity to the seed
    at every seed row, so the window at the growing edge can be checked."""

    def __init__(self, family: Family, states, twins, covered, limit, window):
        self.family, self.states, self.limit, self.window = family, states, limit, window
        self.covered = covered
        seed = family.seed
        self.seed_states = states[seed.clip]
        self.mirrored_seed = mirror_states(self.seed_states, twins)
        self.lo, self.hi = seed.start, seed.end          # seed rows [lo, hi)
        base = np.arange(self.lo, self.hi)
        self.sims = {int(r): v for r, v in zip(base, self._sims(base).T)}   # row -> (members,)
        base_distance = 1.0 - np.mean([self.sims[int(r)] for r in base], axis=0)
        # a member chaining brought in further than the limit may stay as far
        self.allowed = np.maximum(limit, base_distance) + 1e-12

    def _sims(self, seed_rows: np.ndarray) -> np.ndarray:
        """Similarity of every member to the seed at these seed rows: (members, rows)."""
        out = np.empty((len(self.family.members), seed_rows.size))
        for k, member in enumerate(self.family.members):
            rows = _rows(member, seed_rows - self.family.seed.start)
            rows = np.clip(rows, 0, self.states[member.clip].shape[0] - 1)
            source = self.mirrored_seed if RELATION_TABLE[member.relation].mirrored else self.seed_states
            out[k] = np.abs(np.einsum("njc,njc->nj", source[seed_rows],
                                      self.states[member.clip][rows])).mean(axis=1)
        return out

    def _spans(self, lo: int, hi: int):
        offsets = np.array([lo, hi - 1]) - self.family.seed.start
        for m in self.family.members:
            r = _rows(m, offsets)
            yield m, int(r.min()), int(r.max()) + 1

    def _fits(self, lo: int, hi: int) -> bool:
        spans = list(self._spans(lo, hi))
        for k, (m, s, e) in enumerate(spans):
            if s < 0 or e > self.states[m.clip].shape[0] or self.covered[m.clip][s:e].any():
                return False
            for m2, s2, e2 in spans[:k]:
                if m2.clip == m.clip and s < e2 and s2 < e:
                    return False
        return True

    def _try(self, row: int, lo: int, hi: int) -> bool:
        """Take seed row ``row`` in when every member's window at that edge matches."""
        if row < 0 or row >= self.seed_states.shape[0] or not self._fits(lo, hi):
            return False
        self.sims[row] = self._sims(np.array([row]))[:, 0]
        edge = range(row, row + self.window) if row < self.lo else range(row - self.window + 1, row + 1)
        distance = 1.0 - np.mean([self.sims[r] for r in edge], axis=0)
        if np.any(distance > self.allowed):
            return False
        self.lo, self.hi = lo, hi
        return True

    def grow(self, max_rows: int) -> None:
        while self.hi - self.lo < max_rows and self._try(self.hi, self.lo, self.hi + 1):
            pass
        while self.hi - self.lo < max_rows and self._try(self.lo - 1, self.lo - 1, self.hi):
            pass
        # a window that matches may reach a few rows past where the copies agree:
        # the phrase ends where its copies' rows stop being within the limit
        far = lambda r: 1.0 - float(np.mean(self.sims[r][1:])) > self.limit  # noqa: E731
        while self.hi - self.lo > self.window and far(self.hi - 1):
            self.hi -= 1
        while self.hi - self.lo > self.window and far(self.lo):
            self.lo += 1
        mean = np.mean([self.sims[r] for r in range(self.lo, self.hi)], axis=0)
        moved = self.lo - self.family.seed.start
        for (m, s, e), sim in zip(list(self._spans(self.lo, self.hi)), mean):
            n = self.states[m.clip].shape[0]
            m.start, m.end = max(0, s), min(n, e)
            m.distance = float(max(0.0, 1.0 - sim))
            # the alignment, from now on, is to the phrase's first row
            m.anchor += -moved / m.tempo if RELATION_TABLE[m.relation].reversed else moved / m.tempo


def form_families(table: MatchTable, states: dict[int, np.ndarray], twins: np.ndarray,
                  window: int, limit: float, progress=None) -> list[Family]:
    """Families from a match table (module docstring). states: {clip id: (N, J, 4)}
    at the analysis rate, the rows the matches count."""
    table = table.sorted()
    if len(table) == 0:
        return []
    keys = table.query_clip * (1 << 32) + table.window_row
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    stops = np.r_[starts[1:], keys.size]
    where = dict(zip(keys[starts].tolist(), zip(starts.tolist(), stops.tolist())))
    best = table.distance[starts]
    seeds = starts[np.lexsort((table.window_row[starts], table.query_clip[starts], np.round(best, 12)))]
    covered = {c: np.zeros(s.shape[0], bool) for c, s in states.items()}
    families: list[Family] = []
    for n, k in enumerate(seeds):
        if progress is not None and n % 4096 == 0:
            progress(n, seeds.size)
        clip, row = int(table.query_clip[k]), int(table.window_row[k])
        if covered[clip][row:row + window].any():
            continue
        family = _gather(table, where, clip, row, window, covered)
        if len(family.members) < 2:
            continue
        _Grower(family, states, twins, covered, limit, window).grow(MAX_GROWTH * window)
        for m in family.members:
            covered[m.clip][m.start:m.end] = True
        families.append(family)
    if progress is not None:
        progress(seeds.size, seeds.size)
    return families


def _gather(table: MatchTable, where: dict, clip: int, row: int, window: int, covered) -> Family:
    """The seed and every match chained to it (rule 2), breadth first."""
    family = Family([Member(clip, row, row + window, 0, 1.0, 0.0, float(row))])
    queue = [0]
    while queue:
        parent = family.members[queue.pop(0)]
        lo_hi = where.get(parent.clip * (1 << 32) + parent.start)
        if lo_hi is None:
            continue
        for k in range(*lo_hi):
            b, j, span = int(table.place_clip[k]), int(table.place_row[k]), int(table.span[k])
            if covered[b][j:j + span + 1].any():
                continue
            if any(m.clip == b and j < m.end and m.start < j + span + 1 for m in family.members):
                continue
            relation = compose_relations(parent.relation, int(table.relation[k]))
            tempo = parent.tempo * float(table.tempo[k])
            # the row aligned with the seed's first row: the seed's first row lies
            # (anchor − start)/tempo rows into the parent's window, then along the edge
            into = (parent.anchor - parent.start) / float(table.tempo[k])
            anchor = (j + span - into) if int(table.relation[k]) & 1 else (j + into)
            family.members.append(Member(b, j, j + span + 1, relation, tempo,
                                         float(table.distance[k]), float(anchor)))
            queue.append(len(family.members) - 1)
    return family


def refine_families(families: list[Family], step: int, states: dict[int, np.ndarray],
                    twins: np.ndarray, window: int, limit: float,
                    tempo_step: float = 1.0) -> list[Family]:
    """Families found on every ``step``-th row, their members set on every row:
    each member's rows and alignment scaled by ``step``; each copy's tempo and
    alignment to the first member re-chosen at the full rate, the best mean
    distance over the phrase among tempos within one coarse tempo step
    (``tempo_step``, the ratio of neighbouring tempos of the coarse grid) and
    alignments within one coarse row; then each family's phrase grown and trimmed
    again (rules 4 and 5) with ``window`` rows, in the families' order, earlier
    families' phrases kept out. states: {clip id: (N, J, 4)} at the full rate."""
    covered = {c: np.zeros(s.shape[0], bool) for c, s in states.items()}
    factors = np.float64(tempo_step) ** np.linspace(-1.0, 1.0, 9)
    shifts = np.linspace(-step, step, 2 * step + 1)
    out = []
    for coarse in families:
        family = Family([Member(m.clip, m.start * step, (m.end - 1) * step + 1, m.relation,
                                m.tempo, m.distance, m.anchor * step) for m in coarse.members])
        seed = family.seed
        seed_rows = np.arange(seed.start, seed.end)
        sources = {False: states[seed.clip][seed_rows]}
        sources[True] = mirror_states(sources[False], twins)
        for m in family.members[1:]:
            _realign(m, sources[RELATION_TABLE[m.relation].mirrored], seed_rows - seed.start,
                     states[m.clip], factors, shifts)
        _Grower(family, states, twins, covered, limit, window).grow(MAX_GROWTH * window)
        for m in family.members:
            covered[m.clip][m.start:m.end] = True
        out.append(family)
    return out


def _realign(member: Member, seed_states: np.ndarray, offsets: np.ndarray, states: np.ndarray,
             factors: np.ndarray, shifts: np.ndarray) -> None:
    """The member's tempo and anchor with the least mean distance to the seed's
    rows (first in order on a tie: the nearest to the coarse ones come first)."""
    order = np.lexsort((np.abs(shifts)[None, :].repeat(factors.size, 0).ravel(),
                        np.abs(np.log(factors))[:, None].repeat(shifts.size, 1).ravel()))
    tempos = (member.tempo * factors)[:, None].repeat(shifts.size, 1).ravel()[order]
    anchors = (member.anchor + shifts)[None, :].repeat(factors.size, 0).ravel()[order]
    step = offsets[None, :] / tempos[:, None]
    x = anchors[:, None] - step if RELATION_TABLE[member.relation].reversed else anchors[:, None] + step
    rows = np.rint(x).astype(np.int64)
    inside = np.all((rows >= 0) & (rows < states.shape[0]), axis=1)
    if not inside.any():
        return
    rows = np.clip(rows, 0, states.shape[0] - 1)
    sims = np.abs(np.einsum("mjc,kmjc->kmj", seed_states, states[rows])).mean(axis=2)
    distance = np.where(inside, 1.0 - sims.mean(axis=1), np.inf)
    best = int(np.argmin(distance))
    member.tempo, member.anchor = float(tempos[best]), float(anchors[best])
