"""Phrase queries: "find (reflected, reversed, re-timed) repeats of this phrase".

A phrase is sampled at the index's analysis rate; a hit is a path through a
clip's frames, t0 + offset/tempo (or backwards for ``reversed``), scored by the
mean paper distance between the phrase's samples (mirrored for ``reflected``)
and the frames on the path — the exact cross-spectrum read along a diagonal,
slanted for tempo, or an anti-diagonal. Hits at most ``max_deg`` (equivalent
angle of the mean distance) are kept; of overlapping hits the best; the query's
own place is never a hit.

Candidates come from the pose index's embeddings. Exact mode bounds every path
in every clip with one matrix product: D_paper ≥ D_chordal / 2 per sample, and
D_chordal = 1 − e·e', so the mean of (1 − e·e')/2 along a path never exceeds
its mean paper distance; paths are verified in order of that bound until no
unverified one can enter the top K, so exact mode returns what a scan of every
path in every clip returns. Approximate mode estimates the bound with a few
anchor samples, over the clips an IVF index names as their neighbours.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .index.pose import ANALYSIS_FPS, PoseIndex, split_id
from .kinematics import mirror_states
from .spectra.matrices import similarity
from .spectra.metrics import distance_from_angle, embed, equivalent_angle

DEFAULT_MAX_DEG = 20.0
APPROX_ANCHORS = 8
APPROX_NEIGHBOURS = 400
#: approximate mode keeps paths whose anchor estimate is within this factor of the limit
APPROX_SLACK = 1.1


@dataclass(frozen=True)
class Phrase:
    """A query: the sampled states of a phrase and what to look for."""

    samples: np.ndarray        # (M, J, 4) at the analysis rate, already mirrored if reflected
    offsets: np.ndarray        # (M,) seconds from the phrase's start
    duration: float            # seconds
    reflected: bool = False
    reversed: bool = False
    tempos: tuple = (1.0,)
    max_deg: float = DEFAULT_MAX_DEG
    top: int = 10
    own_clip: int | None = None
    own_frames: tuple[int, int] | None = None   # source frames [start, end) of the query


@dataclass
class Hit:
    clip_id: int
    clip: str
    start: int            # source frames, end exclusive
    end: int
    distance: float       # mean paper distance along the path
    tempo: float
    reflected: bool
    reversed: bool

    @property
    def score(self) -> float:
        return 1.0 - self.distance

    def to_dict(self) -> dict:
        return {"clip": self.clip, "start": int(self.start), "end": int(self.end),
                "score": round(self.score, 6),
                "distance_deg": round(float(equivalent_angle(self.distance)), 3),
                "reflected": self.reflected, "reversed": self.reversed,
                "tempo": round(float(self.tempo), 4)}


def tempo_grid(low: float, high: float, duration: float, rate: float = ANALYSIS_FPS) -> tuple:
    """Tempos from low to high, spaced so the phrase's end moves by about one
    analysis frame from one tempo to the next. Tempo > 1: the hit is faster."""
    if not (0 < low <= high) or high / low > 4:
        raise ParameterError(f"tempo range {low:g}-{high:g} must be positive, low <= high, "
                             "within a factor of 4")
    if low == high:
        return (float(low),)
    frames = max(2.0, duration * rate)
    steps = int(np.ceil(np.log(high / low) / np.log1p(1.0 / frames))) + 1
    return tuple(float(t) for t in np.geomspace(low, high, min(steps, 64)))


def parse_tempo(text: str) -> tuple[float, float]:
    """'0.75-1.33' -> (0.75, 1.33); '1' -> (1, 1)."""
    try:
        parts = [float(x) for x in text.split("-")]
    except ValueError:
        raise ParameterError(f"tempo range {text!r} is not 'LOW-HIGH', e.g. 0.75-1.33") from None
    if len(parts) == 1:
        parts = parts * 2
    if len(parts) != 2:
        raise ParameterError(f"tempo range {text!r} is not 'LOW-HIGH', e.g. 0.75-1.33")
    return parts[0], parts[1]


def make_phrase(states: np.ndarray, fps: float, start: int, end: int, twins: np.ndarray, *,
                reflected=False, reversed=False, tempo=(1.0, 1.0), max_deg=DEFAULT_MAX_DEG,
                top=10, own_clip=None, rate: float = ANALYSIS_FPS) -> Phrase:
    """Sample frames [start, end) of a state sequence (N, J, 4) at ``rate``."""
    n = states.shape[0]
    if not (0 <= start < end <= n):
        raise ParameterError(f"phrase frames [{start}, {end}) are outside the clip's 0..{n}")
    duration = (end - 1 - start) / fps
    if duration * rate < 3:
        raise ParameterError(f"the phrase is too short ({end - start} frames); "
                             f"give at least {int(np.ceil(3 * fps / rate)) + 1} frames")
    if not (0 < max_deg < 180):
        raise ParameterError(f"max distance must be between 0 and 180 degrees, got {max_deg}")
    if top < 1:
        raise ParameterError(f"top must be at least 1, got {top}")
    count = int(np.floor(duration * rate)) + 1
    offsets = np.arange(count) / rate
    frames = start + np.rint(offsets * fps).astype(np.intp)
    samples = states[np.minimum(frames, end - 1)].astype(np.float64)
    if reflected:
        samples = mirror_states(samples, twins)
    return Phrase(samples, offsets, duration, reflected, reversed,
                  tempo_grid(*tempo, duration, rate), max_deg, top, own_clip, (start, end))


def path_offsets(phrase: Phrase, rate: float = ANALYSIS_FPS) -> np.ndarray:
    """Analysis-frame offset of every sample from the path's first frame, per tempo.
    -> (T, M) int; reversed paths run from the last offset down to 0."""
    pos = np.rint(phrase.offsets[None, :] * rate / np.asarray(phrase.tempos)[:, None]).astype(np.intp)
    if phrase.reversed:
        pos = pos[:, -1:] - pos
    return pos


def path_distances(phrase: Phrase, states: np.ndarray, pos: np.ndarray, tempo_idx: np.ndarray,
                   starts: np.ndarray) -> np.ndarray:
    """Mean paper distance along K paths (tempo index, start row) through ``states``
    (R, J, 4): the exact cross-spectrum of the samples against the rows the paths
    touch, read along each path. -> (K,)."""
    rows = starts[:, None] + pos[tempo_idx]                          # (K, M)
    needed, where = np.unique(rows, return_inverse=True)
    z = similarity(phrase.samples, states[needed].astype(np.float64))   # (M, U)
    where = where.reshape(rows.shape)
    return 1.0 - z[np.arange(rows.shape[1])[None, :], where].mean(axis=1)


def assemble(phrase: Phrase, found: dict[int, list], index: PoseIndex) -> list[Hit]:
    """Hits from verified paths (clip id -> [(tempo index, t0, span, mean)]): source
    frames, best first, overlapping ones merged, the query's own place dropped, at
    most K."""
    if not found:
        return []
    clip = np.concatenate([np.full(len(v), c) for c, v in found.items()])
    paths = np.concatenate([np.asarray(v, dtype=np.float64).reshape(-1, 4) for v in found.values()])
    return _greedy(phrase, index, clip.astype(np.int64), paths[:, 0].astype(np.intp),
                   paths[:, 1].astype(np.int64), paths[:, 2].astype(np.int64), paths[:, 3])


def _greedy(phrase, index, clip, tempo, t0, span, dist) -> list[Hit]:
    from .motifs import analysis_frames
    start = np.empty(clip.size, np.int64)
    end = np.empty(clip.size, np.int64)
    for c in np.unique(clip):      # analysis frames -> source frames, per clip
        entry = index.entries[int(c)]
        idx = analysis_frames(entry.frames, entry.fps, ANALYSIS_FPS)
        sel = clip == c
        start[sel] = idx[t0[sel]]
        end[sel] = idx[np.minimum(t0[sel] + span[sel], idx.size - 1)] + 1
    tempos = np.asarray(phrase.tempos)[tempo]
    order = np.lexsort((tempos, start, clip, np.round(dist, 12)))
    if phrase.own_clip is not None and phrase.own_frames is not None:
        a, b = phrase.own_frames
        own = (clip == phrase.own_clip) & (start < b) & (a < end)
        order = order[~own[order]]
    kept: list[Hit] = []
    for k in order:
        c, s, e = int(clip[k]), int(start[k]), int(end[k])
        if any(h.clip_id == c and s < h.end and h.start < e for h in kept):
            continue
        kept.append(Hit(c, index.entries[c].name, s, e, float(dist[k]), float(tempos[k]),
                        phrase.reflected, phrase.reversed))
        if len(kept) == phrase.top:
            break
    return kept


def _bounded_starts(inner: np.ndarray, sample_rows: np.ndarray, pos: np.ndarray,
                    end_of: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Path starts whose bound is under the limit, from inner products of samples
    with the embedded frames: inner (S, G) for the samples ``sample_rows``.

    bound = mean over those samples of (1 − e_m·e_row) / 2. Over all samples it is a
    true lower bound of the path's mean paper distance (D_paper ≥ D_chordal / 2);
    over a few anchors it is an estimate. Returns (tempo index, start row, bound)."""
    g = inner.shape[1]
    tempos, starts, bounds = [], [], []
    for t in range(pos.shape[0]):
        span = int(pos[t].max())
        length = g - span
        if length <= 0:
            continue
        acc = np.zeros(length, np.float32)
        for k, m in enumerate(sample_rows):
            acc += inner[k, pos[t, m]:pos[t, m] + length]
        bound = (1.0 - acc / len(sample_rows)) / 2.0
        rows = np.flatnonzero(bound <= limit + 1e-6)
        rows = rows[rows + span < end_of[rows]]                 # inside one clip
        tempos.append(np.full(rows.size, t))
        starts.append(rows)
        bounds.append(bound[rows])
    if not starts:
        return np.zeros(0, np.intp), np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(tempos), np.concatenate(starts), np.concatenate(bounds).astype(np.float64)


def _candidate_rows(phrase: Phrase, index: PoseIndex, anchors: np.ndarray) -> np.ndarray:
    """Rows of the clips that hold an approximate neighbour of some anchor."""
    _, ids = index.search(embed(phrase.samples[anchors], dtype=np.float32), APPROX_NEIGHBOURS)
    clips = np.unique(split_id(ids[ids >= 0])[0])
    ranges = [np.arange(index.entries[int(c)].offset,
                        index.entries[int(c)].offset + index.entries[int(c)].count)
              for c in clips if int(c) in index.entries]
    return np.concatenate(ranges) if ranges else np.zeros(0, np.int64)


def search_phrase(phrase: Phrase, index: PoseIndex, exact: bool = True) -> list[Hit]:
    """Candidates from the index, verified on the exact cross-spectrum, ranked.

    Exact: the bound over every sample, on every frame, so nothing is missed.
    Approximate: the clips the IVF/flat index names as neighbours of a few anchor
    samples, ranked by the anchors' estimate. Either way candidates are verified
    in order of their bound until no unverified one can enter the top K."""
    if index.states.shape[0] == 0:
        return []
    pos = path_offsets(phrase)
    limit = float(distance_from_angle(phrase.max_deg))
    clip_of, start_of, end_of = index.row_tables()
    samples = embed(phrase.samples, dtype=np.float32)
    if exact:
        rows = None
        sample_rows = np.arange(pos.shape[1])
        inner = samples @ index.embeddings().T
        region_end = end_of
    else:
        sample_rows = np.unique(np.linspace(0, pos.shape[1] - 1, APPROX_ANCHORS).round().astype(int))
        if index.factory == "Flat":
            # a flat index is one matrix product: anchors against every frame
            rows, region_end = None, end_of
            inner = samples[sample_rows] @ index.embeddings().T
        else:
            rows = _candidate_rows(phrase, index, sample_rows)
            if rows.size == 0:
                return []
            inner = samples[sample_rows] @ index.embeddings()[rows].T
            # compressed rows: a path may not run past the end of its clip's range
            region_end = np.searchsorted(rows, end_of[rows], side="left")
    tempo_idx, starts, bounds = _bounded_starts(inner, sample_rows, pos, region_end,
                                                limit if exact else limit * APPROX_SLACK)
    if rows is not None:
        starts = rows[starts]
    return _verify_lazily(phrase, index, pos, tempo_idx, starts, bounds, clip_of, start_of, limit)


def _verify_lazily(phrase, index, pos, tempo_idx, starts, bounds, clip_of, start_of, limit):
    """Exact distances in order of bound, stopping once the top K cannot change:
    every unverified candidate's distance is at least its bound, which exceeds
    the K-th kept distance (for approximate mode, the same rule on estimates)."""
    verified: list[tuple] = []
    hits: list[Hit] = []
    done, next_check = 0, 1
    chunk = 8192
    total = bounds.size
    if total == 0:
        return hits
    # the order only decides when to stop, never the result: a partial sort first
    head = min(total, 8 * chunk)
    order = np.argpartition(bounds, head - 1)[:head] if head < total else np.arange(total)
    order = order[np.argsort(bounds[order])]
    lo = 0
    while lo < order.size:
        if len(hits) == phrase.top and bounds[order[lo]] > hits[-1].distance + 1e-9:
            break
        batch = order[lo:lo + chunk]
        lo += chunk
        if lo >= order.size and order.size < total:   # the head was not enough
            rest = np.setdiff1d(np.arange(total), order, assume_unique=True)
            order = np.concatenate([order, rest[np.argsort(bounds[rest])]])
        d = path_distances(phrase, index.states, pos, tempo_idx[batch], starts[batch])
        good = np.flatnonzero(d <= limit)
        verified.append((tempo_idx[batch[good]], starts[batch[good]], d[good]))
        done += 1
        if done == next_check or lo >= order.size:   # re-rank now and then: O(n log n) in all
            next_check *= 2
            hits = _ranked(phrase, index, pos, verified, clip_of, start_of)
    return _ranked(phrase, index, pos, verified, clip_of, start_of)


def _ranked(phrase, index, pos, verified, clip_of, start_of) -> list[Hit]:
    tempo = np.concatenate([v[0] for v in verified]) if verified else np.zeros(0, np.intp)
    if tempo.size == 0:
        return []
    rows = np.concatenate([v[1] for v in verified])
    dist = np.concatenate([v[2] for v in verified])
    clip = clip_of[rows]
    t0 = rows - start_of[rows]
    return _greedy(phrase, index, clip, tempo.astype(np.intp), t0, pos[tempo].max(axis=1), dist)
