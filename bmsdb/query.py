"""Phrase queries: "find (reflected, reversed, re-timed) repeats of this phrase".

A phrase is sampled at the index's analysis rate; a hit is a path through a
clip's frames, t0 + offset/tempo (or backwards for ``reversed``), scored by the
mean paper distance between the phrase's samples (mirrored for ``reflected``)
and the frames on the path — the exact cross-spectrum read along a diagonal,
slanted for tempo, or an anti-diagonal. Hits at most ``max_deg`` (equivalent
angle of the mean distance) are kept; of overlapping hits the best; the query's
own place is never a hit.

Candidates come from the pose index. In exact mode every sample is searched for
every frame within chordal distance 2τ (τ the paper threshold): a path whose
mean is ≤ τ has a sample within τ (paper), hence within 2τ (chordal, since
D_paper ≤ D_chordal ≤ 2·D_paper), so no qualifying path is missed and exact
mode returns what a scan of every path in every clip returns. Approximate mode
asks the top-k neighbours of a few anchor samples instead.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .index.pose import ANALYSIS_FPS, PoseIndex, split_id
from .kinematics import mirror_states
from .spectra.matrices import similarity
from .spectra.metrics import distance_from_angle, embed, equivalent_angle

DEFAULT_MAX_DEG = 25.0
APPROX_ANCHORS = 8
APPROX_NEIGHBOURS = 200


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


def scan_clip(phrase: Phrase, clip_states: np.ndarray, candidates: np.ndarray | None = None
              ) -> list[tuple[int, int, int, float]]:
    """Paths under the threshold in one clip: (tempo index, t0, span, mean distance).

    clip_states: (R, J, 4) at the analysis rate; candidates: optional (T, R) bool,
    the (tempo, t0) pairs to evaluate (all when None)."""
    pos = path_offsets(phrase)
    span = pos.max(axis=1)                                   # (T,)
    r = clip_states.shape[0]
    dist = 1.0 - similarity(phrase.samples, clip_states)      # (M, R) paper metric
    limit = float(distance_from_angle(phrase.max_deg))
    out = []
    for t in range(pos.shape[0]):
        valid = r - span[t]
        if valid <= 0:
            continue
        if candidates is None:
            t0 = np.arange(valid)
        else:
            t0 = np.flatnonzero(candidates[t, :valid])
            if t0.size == 0:
                continue
        means = dist[np.arange(pos.shape[1])[None, :], t0[:, None] + pos[t][None, :]].mean(axis=1)
        for k in np.flatnonzero(means <= limit):
            out.append((t, int(t0[k]), int(span[t]), float(means[k])))
    return out


def assemble(phrase: Phrase, found: dict[int, list], index: PoseIndex) -> list[Hit]:
    """Hits from scanned paths: source frames, merged, own place dropped, top K."""
    from .motifs import analysis_frames
    candidates = []
    for clip_id, paths in found.items():
        entry = index.entries[clip_id]
        idx = analysis_frames(entry.frames, entry.fps, ANALYSIS_FPS)
        for t, t0, span, mean in paths:
            start, end = int(idx[t0]), int(idx[min(t0 + span, idx.size - 1)]) + 1
            candidates.append(Hit(clip_id, entry.name, start, end, mean, phrase.tempos[t],
                                  phrase.reflected, phrase.reversed))
    candidates.sort(key=lambda h: (h.distance, h.clip_id, h.start, h.tempo))
    kept: list[Hit] = []
    for hit in candidates:
        if phrase.own_clip == hit.clip_id and phrase.own_frames is not None and \
                hit.start < phrase.own_frames[1] and phrase.own_frames[0] < hit.end:
            continue
        if any(k.clip_id == hit.clip_id and hit.start < k.end and k.start < hit.end for k in kept):
            continue
        kept.append(hit)
        if len(kept) == phrase.top:
            break
    return kept


def candidate_paths(phrase: Phrase, index: PoseIndex, exact: bool) -> dict[int, np.ndarray]:
    """(tempo, t0) pairs worth scanning, per clip id, from the pose index."""
    pos = path_offsets(phrase)
    vectors = embed(phrase.samples, dtype=np.float32)
    tau = float(distance_from_angle(phrase.max_deg))
    if exact:
        hits = index.range_search(vectors, 1.0 - min(1.0, 2.0 * tau), exact=True)
        rows = range(len(vectors))
    else:
        rows = np.unique(np.linspace(0, len(vectors) - 1, APPROX_ANCHORS).round().astype(int))
        _, ids = index.search(vectors[rows], APPROX_NEIGHBOURS, exact=False)
        hits = [i[i >= 0] for i in ids]
    out: dict[int, np.ndarray] = {}
    for row, ids in zip(rows, hits):
        if len(ids) == 0:
            continue
        clips, frames = split_id(ids)
        for clip_id in np.unique(clips):
            entry = index.entries.get(int(clip_id))
            if entry is None:
                continue
            f = frames[clips == clip_id]
            mask = out.setdefault(int(clip_id), np.zeros((pos.shape[0], entry.count), bool))
            for t in range(pos.shape[0]):
                t0 = f - pos[t, row]
                t0 = t0[(t0 >= 0) & (t0 < entry.count)]
                mask[t, t0] = True
    return out


def search_phrase(phrase: Phrase, index: PoseIndex, exact: bool = True) -> list[Hit]:
    """Candidates from the index, verified on the exact cross-spectrum, ranked."""
    found = {}
    for clip_id, mask in candidate_paths(phrase, index, exact).items():
        paths = scan_clip(phrase, index.clip_states(clip_id), mask)
        if paths:
            found[clip_id] = paths
    return assemble(phrase, found, index)
