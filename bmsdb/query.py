"""Phrase queries: "find (reflected, reversed, re-timed) repeats of this phrase".

A phrase is sampled at the index's analysis rate; a hit is a path through a
clip's frames, scored by the mean paper distance between the phrase's samples
(mirrored for ``reflected``) and the frames on the path. Two variants:

``paths`` (the default)
    t0 + offset/tempo for each tempo of a grid (or backwards for ``reversed``):
    the exact cross-spectrum read along a diagonal, slanted for tempo, or an
    anti-diagonal.
``band``
    each sample may land on any frame of its tempo band, [t0 + offset/high,
    t0 + offset/low]: the relaxation of dynamic time warping in that band to
    independent steps, so timing may vary within a phrase. Still one matrix
    product and a sliding maximum per sample; exact copies stay exact (distance
    0) and the band reduces to a path at tempo 1-1.

The footing (``footing``): on the pose index's states (bmsdb.poses), ``local``
(what an archive's phrase query uses) reads each limb segment and the head in
the frame of the part it hangs from, as joint rotations are parent-relative;
``heading`` compares the states as stored (and any other states, joint
rotations among them). Both sides are read the same way, so copies stay exact.

The K best hits come back whatever their distance, each with a ``confidence``
(how far under a typical place of the archive it lies); ``max_deg`` (the
equivalent angle of the mean distance), when given, filters them. Of nearby
hits the best: with ``spacing`` None hits never overlap; with a fraction s,
their starts lie at least s·(phrase length) apart (the matrix-profile
convention for trivial matches is 1/4), so the cycles of a periodic phrase are
repeats of their own. The query's own place is never a hit.

Exact mode returns what a scan of every path in every clip returns
(tests/naive_query.py), in a cascade of bounds that never exceed a path's mean
paper distance D (see :func:`_exact_search`): a floor per path start for every
tempo at once, from the paper similarities of a few anchor samples with every
frame and the triangle inequality of √D, a metric; then, for the starts whose
floor can still beat the K-th hit, the float32 bound of each of their paths
from every sample; then float64 verification in order of bound until no
unverified path can enter the top K.
Approximate mode estimates the bound with a few anchor samples, over the clips
the pose index (faiss, on the chordal embedding) names as their neighbours.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import ParameterError
from .index.pose import ANALYSIS_FPS, PoseIndex, split_id
from .kinematics import mirror_states
from .poses import FOOTINGS, read_footing
from .spectra.matrices import similarity
from .spectra.metrics import distance_from_angle, embed, equivalent_angle

#: no distance filter unless the caller asks for one: the K best always come back
DEFAULT_MAX_DEG = None
#: the filter a phrase built by hand with make_phrase keeps unless told otherwise
#: (its callers, planted-copy tests among them, want only near copies)
PHRASE_MAX_DEG = 20.0
VARIANTS = ("paths", "band")
DEFAULT_VARIANT = "paths"
#: tempo range a phrase query searches unless told otherwise (issue 12)
DEFAULT_TEMPO = (0.8, 1.25)
#: how an archive's phrase query reads the pose index (bmsdb.poses.FOOTINGS): each
#: segment in the frame of the part it hangs from (issue 18: P@10 0.700 -> 0.806)
DEFAULT_FOOTING = "local"
#: hits at least this fraction of the phrase apart (the matrix-profile exclusion zone)
NATURAL_SPACING = 0.25
APPROX_ANCHORS = 8
APPROX_NEIGHBOURS = 400
#: approximate mode keeps paths whose anchor estimate is within this factor of the limit
APPROX_SLACK = 1.1
#: an approximate search whose candidate clips hold more than this fraction of the
#: index reads the whole index with the phrase's footing once, and keeps it (the
#: same values either way: the reading is frame by frame)
READ_ALL = 0.25
#: lowest bounds kept per tempo before verification (the scan widens if they do not settle it)
HEAD_PER_TOP = 512
MIN_HEAD = 8192


@dataclass(frozen=True)
class Phrase:
    """A query: the sampled states of a phrase and what to look for."""

    samples: np.ndarray        # (M, J, 4) at the analysis rate, already mirrored if reflected
    offsets: np.ndarray        # (M,) seconds from the phrase's start
    duration: float            # seconds
    reflected: bool = False
    reversed: bool = False
    tempos: tuple = (1.0,)     # the grid of the paths variant
    max_deg: float | None = DEFAULT_MAX_DEG
    top: int = 10
    own_clip: int | None = None
    own_frames: tuple[int, int] | None = None   # source frames [start, end) of the query
    variant: str = DEFAULT_VARIANT
    tempo_range: tuple[float, float] = (1.0, 1.0)
    spacing: float | None = None   # None: hits never overlap; else fraction of the phrase
    footing: str = "heading"       # how samples and stored states are read (bmsdb.poses.FOOTINGS)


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
    #: 1 − distance / (a typical path's distance in the archive searched), in [0, 1]
    confidence: float = 0.0

    @property
    def score(self) -> float:
        return 1.0 - self.distance

    @property
    def distance_deg(self) -> float:
        return float(equivalent_angle(self.distance))

    def to_dict(self) -> dict:
        return {"clip": self.clip, "start": int(self.start), "end": int(self.end),
                "score": round(self.score, 6),
                "distance_deg": round(self.distance_deg, 3),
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
                reflected=False, reversed=False, tempo=(1.0, 1.0), max_deg=PHRASE_MAX_DEG,
                top=10, own_clip=None, rate: float = ANALYSIS_FPS, variant: str = DEFAULT_VARIANT,
                spacing: float | None = None, footing: str = "heading") -> Phrase:
    """Sample frames [start, end) of a state sequence (N, J, 4) at ``rate``.
    ``max_deg`` None: no filter (what :func:`bmsdb.retrieval.phrase_query` passes).
    ``footing``: ``heading`` compares the states as given; ``local`` (states on
    the footing of :mod:`bmsdb.poses` only) reads samples and the index locally."""
    n = states.shape[0]
    if not (0 <= start < end <= n):
        raise ParameterError(f"phrase frames [{start}, {end}) are outside the clip's 0..{n}")
    duration = (end - 1 - start) / fps
    if duration * rate < 3:
        raise ParameterError(f"the phrase is too short ({end - start} frames); "
                             f"give at least {int(np.ceil(3 * fps / rate)) + 1} frames")
    if max_deg is not None and not (0 < max_deg < 180):
        raise ParameterError(f"max distance must be between 0 and 180 degrees, got {max_deg}")
    if top < 1:
        raise ParameterError(f"top must be at least 1, got {top}")
    if variant not in VARIANTS:
        raise ParameterError(f"unknown matching variant {variant!r}; choose one of {', '.join(VARIANTS)}")
    if footing not in FOOTINGS:
        raise ParameterError(f"unknown footing {footing!r}; choose one of {', '.join(FOOTINGS)}")
    if spacing is not None and not (0 < spacing <= 1):
        raise ParameterError(f"spacing must be a fraction of the phrase in (0, 1], got {spacing}")
    count = int(np.floor(duration * rate)) + 1
    offsets = np.arange(count) / rate
    frames = start + np.rint(offsets * fps).astype(np.intp)
    samples = states[np.minimum(frames, end - 1)].astype(np.float64)
    if reflected:
        samples = mirror_states(samples, twins)
    grid = tempo_grid(*tempo, duration, rate)
    return Phrase(samples, offsets, duration, reflected, reversed, grid, max_deg, top, own_clip,
                  (start, end), variant, (float(tempo[0]), float(tempo[1])), spacing, footing)


def path_offsets(phrase: Phrase, rate: float = ANALYSIS_FPS) -> np.ndarray:
    """Analysis-frame offset of every sample from the path's first frame, per tempo.
    -> (T, M) int; reversed paths run from the last offset down to 0."""
    pos = np.rint(phrase.offsets[None, :] * rate / np.asarray(phrase.tempos)[:, None]).astype(np.intp)
    if phrase.reversed:
        pos = pos[:, -1:] - pos
    return pos


def band_windows(phrase: Phrase, rate: float = ANALYSIS_FPS) -> tuple[np.ndarray, np.ndarray]:
    """The band variant: the frames [lo_m, hi_m] (offsets from the path's first
    frame) where sample m may land, from the tempo range. -> two (M,) int;
    reversed phrases run from the far end back to 0."""
    low, high = phrase.tempo_range
    lo = np.rint(phrase.offsets * rate / high).astype(np.intp)
    hi = np.rint(phrase.offsets * rate / low).astype(np.intp)
    if phrase.reversed:
        lo, hi = hi[-1] - hi, hi[-1] - lo
    return lo, hi


def _cross(phrase: Phrase, states: np.ndarray, rows: np.ndarray, dense=None):
    """The exact cross-spectrum of the samples at the given rows: (z, where) with
    z[m, where[...]] the similarity of sample m with rows[...]; from ``dense``
    (M, R) float64 when the caller has every row already."""
    if dense is not None:
        return dense, rows
    needed, where = np.unique(rows, return_inverse=True)
    return similarity(phrase.samples, states[needed].astype(np.float64)), where.reshape(rows.shape)


def path_distances(phrase: Phrase, states: np.ndarray, pos: np.ndarray, tempo_idx: np.ndarray,
                   starts: np.ndarray, dense=None) -> np.ndarray:
    """Mean paper distance along K paths (tempo index, start row) through ``states``
    (R, J, 4): the exact cross-spectrum of the samples against the rows the paths
    touch, read along each path. -> (K,)."""
    rows = starts[:, None] + pos[tempo_idx]                          # (K, M)
    z, where = _cross(phrase, states, rows, dense)
    return 1.0 - z[np.arange(rows.shape[1])[None, :], where].mean(axis=1)


def band_distances(phrase: Phrase, states: np.ndarray, starts: np.ndarray, dense=None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The band variant at K start rows: mean over samples of the least paper
    distance in each sample's band. -> (distance (K,), first and last row offset
    of the frames chosen (K,) each)."""
    lo, hi = band_windows(phrase)
    width = int((hi - lo).max()) + 1
    cols = lo[:, None] + np.minimum(np.arange(width)[None, :], (hi - lo)[:, None])   # (M, W)
    rows = starts[:, None, None] + cols[None]                                       # (K, M, W)
    z, where = _cross(phrase, states, rows, dense)
    best = z[np.arange(lo.size)[None, :, None], where]                              # (K, M, W)
    pick = best.argmax(axis=2)
    chosen = np.take_along_axis(cols[None].repeat(starts.size, 0), pick[..., None], 2)[..., 0]
    dist = 1.0 - np.take_along_axis(best, pick[..., None], 2)[..., 0].mean(axis=1)
    return dist, chosen.min(axis=1), chosen.max(axis=1)


def _greedy(phrase, index, clip, tempos, t0, span, dist) -> list[Hit]:
    """Hits from verified paths (clip id, tempo, first analysis row in the clip,
    span in rows, distance): source frames, best first, near ones suppressed
    (see ``spacing``), the query's own place dropped, at most K."""
    from .motifs import analysis_frames
    start = np.empty(clip.size, np.int64)
    end = np.empty(clip.size, np.int64)
    for c in np.unique(clip):      # analysis frames -> source frames, per clip
        entry = index.entries[int(c)]
        idx = analysis_frames(entry.frames, entry.fps, ANALYSIS_FPS)
        sel = clip == c
        start[sel] = idx[t0[sel]]
        end[sel] = idx[np.minimum(t0[sel] + span[sel], idx.size - 1)] + 1
    order = np.lexsort((tempos, start, clip, np.round(dist, 12)))
    rank = np.empty(order.size, np.int64)
    rank[order] = np.arange(order.size)
    alive = np.ones(order.size, bool)
    if phrase.own_clip is not None and phrase.own_frames is not None:
        a, b = phrase.own_frames
        alive &= ~((clip == phrase.own_clip) & (start < b) & (a < end))
    kept: list[Hit] = []
    while len(kept) < phrase.top and alive.any():
        k = int(np.argmin(np.where(alive, rank, order.size)))
        c, s, e = int(clip[k]), int(start[k]), int(end[k])
        kept.append(Hit(c, index.entries[c].name, s, e, float(dist[k]), float(tempos[k]),
                        phrase.reflected, phrase.reversed))
        alive &= ~((clip == c) & _too_close(phrase, index.entries[c].fps, start, end, kept[-1]))
    return kept


def _too_close(phrase: Phrase, fps: float, start, end, hit: Hit):
    """Which of [start, end) (arrays) are the same repeat as a kept hit of their clip?"""
    if phrase.spacing is None:
        return (start < hit.end) & (hit.start < end)
    return np.abs(start - hit.start) < phrase.spacing * phrase.duration * fps


def forward_max(x: np.ndarray, width: int) -> np.ndarray:
    """max(x[..., i:i + width]) for every i: (..., G) -> (..., G − width + 1), by
    doubling (log₂ width passes)."""
    out, span = x, 1
    while 2 * span <= width:
        out = np.maximum(out[..., :-span], out[..., span:])
        span *= 2
    if span < width:
        out = np.maximum(out[..., :out.shape[-1] - (width - span)], out[..., width - span:])
    return out


#: dense paper similarities are float32: a bound read from them is lowered by this
DENSE_SLACK = 1e-5
#: up to this many sample-row pairs exact mode keeps the float64 cross-spectrum to verify from
DENSE_LIMIT = 8_000_000


def paper_rows(samples: np.ndarray, states: np.ndarray) -> np.ndarray:
    """Paper similarity Σⱼ|qⱼ·pⱼ|/J of samples (S, J, 4) against rows (G, J, 4),
    float32 (the spectra's compiled kernel, columns in parallel). -> (S, G)."""
    from .spectra.kernels import paper_similarity_by_columns
    columns = np.ascontiguousarray(np.asarray(states, np.float32).transpose(1, 2, 0))
    out = np.empty((samples.shape[0], columns.shape[2]), np.float32)
    paper_similarity_by_columns(np.ascontiguousarray(samples, np.float32), columns,
                                np.full(samples.shape[1], 1.0 / samples.shape[1], np.float32), out)
    return out


def _bounds(phrase: Phrase, sim: np.ndarray, sample_rows: np.ndarray):
    """Lower bounds of every path's mean paper distance (over all samples; an
    estimate over a few anchors), from the float32 paper similarities of the
    samples ``sample_rows`` with every row, sim (S, G): bound = 1 − mean
    similarity − DENSE_SLACK. Yields (tempo index, span in rows, bound per start
    row) for each tempo (the band variant: one, each sample taking the best row
    of its band)."""
    g = sim.shape[1]
    if phrase.variant == "band":
        lo, hi = band_windows(phrase)
        span = int(hi.max())
        length = g - span
        if length <= 0:
            return
        acc = np.zeros(length, np.float32)
        for k, m in enumerate(sample_rows):
            acc += forward_max(sim[k], int(hi[m] - lo[m]) + 1)[lo[m]:lo[m] + length]
        yield 0, span, 1.0 - acc / len(sample_rows) - DENSE_SLACK
        return
    pos = path_offsets(phrase)
    for t in range(pos.shape[0]):
        span = int(pos[t].max())
        length = g - span
        if length <= 0:
            continue
        acc = np.zeros(length, np.float32)
        for k, m in enumerate(sample_rows):
            acc += sim[k, pos[t, m]:pos[t, m] + length]
        yield t, span, 1.0 - acc / len(sample_rows) - DENSE_SLACK


@dataclass
class _Candidates:
    tempo: np.ndarray       # tempo index per candidate
    start: np.ndarray       # start row
    bound: np.ndarray
    floor: float            # every path left out has a bound at least this
    typical: float          # a typical path's distance (for confidence)


def _bounded_starts(phrase: Phrase, sim: np.ndarray, sample_rows: np.ndarray,
                    end_of: np.ndarray, limit: float, head: int | None) -> _Candidates:
    """Path starts whose bound is under the limit and inside one clip; with
    ``head``, only the lowest ``head`` bounds of each tempo (``floor`` says where
    the cut fell)."""
    tempos, starts, bounds, floor, typical = [], [], [], np.inf, []
    for t, span, bound in _bounds(phrase, sim, sample_rows):
        rows = np.flatnonzero(bound <= limit + 1e-6)
        rows = rows[rows + span < end_of[rows]]                 # inside one clip
        typical.append(float(np.median(bound[rows[::max(1, rows.size // 4096)]])) if rows.size else np.inf)
        if head is not None and rows.size > head:
            part = np.argpartition(bound[rows], head)
            floor = min(floor, float(bound[rows[part[head]]]))
            rows = rows[part[:head]]
        tempos.append(np.full(rows.size, t))
        starts.append(rows)
        bounds.append(bound[rows])
    typical = float(np.median(typical)) + DENSE_SLACK if typical else np.inf
    if not starts:
        return _Candidates(np.zeros(0, np.intp), np.zeros(0, np.int64), np.zeros(0), np.inf, typical)
    return _Candidates(np.concatenate(tempos), np.concatenate(starts),
                       np.concatenate(bounds).astype(np.float64), floor, typical)


def _candidate_rows(samples: np.ndarray, index: PoseIndex, anchors: np.ndarray) -> np.ndarray:
    """Rows of the clips that hold an approximate neighbour of some anchor
    (samples as the index stores them: faiss holds those)."""
    _, ids = index.search(embed(samples[anchors], dtype=np.float32), APPROX_NEIGHBOURS)
    clips = np.unique(split_id(ids[ids >= 0])[0])
    ranges = [np.arange(index.entries[int(c)].offset,
                        index.entries[int(c)].offset + index.entries[int(c)].count)
              for c in clips if int(c) in index.entries]
    return np.concatenate(ranges) if ranges else np.zeros(0, np.int64)


class _ReadRows:
    """The index's states read with a footing for the rows an approximate search
    over an IVF index reads (its candidate clips): read once, looked up by row."""

    def __init__(self, index: PoseIndex, footing: str, rows: np.ndarray):
        rows = np.asarray(rows)
        self.rows = rows if np.all(rows[1:] > rows[:-1]) else np.unique(rows)
        self.read = index.read_as(footing, self.rows)
        self.shape = index.states.shape

    def __getitem__(self, rows):
        if rows is self.rows:
            return self.read
        return self.read[np.searchsorted(self.rows, rows)]

    def position(self, rows) -> np.ndarray:
        """Where rows sit in the reading: a path that starts at a row stays in its
        clip, whose rows are read whole and in order, so it runs on from there."""
        return np.searchsorted(self.rows, rows)


def search_phrase(phrase: Phrase, index: PoseIndex, exact: bool = True) -> list[Hit]:
    """Candidates from the index, verified on the exact cross-spectrum, ranked.

    Exact: bounds over every sample, on every frame, so nothing is missed
    (:func:`_exact_search`). Approximate: the clips the IVF/flat index names as
    neighbours of a few anchor samples, ranked by the anchors' estimate. Either
    way candidates are verified in order of their bound until no unverified one
    can enter the top K; the K best come back whatever their distance unless
    ``max_deg`` filters them."""
    if index.states.shape[0] == 0:
        return []
    limit = np.inf if phrase.max_deg is None else float(distance_from_angle(phrase.max_deg))
    clip_of, start_of, end_of = index.row_tables()
    stored_samples = phrase.samples
    phrase = replace(phrase, samples=read_footing(phrase.samples, phrase.footing))
    if exact:
        return _exact_search(phrase, index, limit, clip_of, start_of, end_of)
    # every row is read (an approximate IVF search reads its candidate clips' below)
    states = index.read_as(phrase.footing) if index.factory == "Flat" else None
    sample_rows = np.unique(np.linspace(0, phrase.samples.shape[0] - 1, APPROX_ANCHORS)
                            .round().astype(int))
    if index.factory == "Flat":
        # a flat index is one product per joint: anchors against every frame
        rows, region_end = None, end_of
        sim = paper_rows(phrase.samples[sample_rows], states)
    else:
        rows = _candidate_rows(stored_samples, index, sample_rows)
        if rows.size == 0:
            return []
        if phrase.footing == "heading" or rows.size > READ_ALL * index.states.shape[0]:
            states = index.read_as(phrase.footing)   # most rows: read all once, and keep
        else:
            states = _ReadRows(index, phrase.footing, rows)
            rows = states.rows
        sim = paper_rows(phrase.samples[sample_rows], states[rows])
        # compressed rows: a path may not run past the end of its clip's range
        region_end = np.searchsorted(rows, end_of[rows], side="left")
    cut = limit * APPROX_SLACK
    head = max(MIN_HEAD, HEAD_PER_TOP * phrase.top)
    found = _bounded_starts(phrase, sim, sample_rows, region_end, cut, head)
    if rows is not None:
        found.start = rows[found.start]
    hits = _verify_lazily(phrase, index, states, found, clip_of, start_of, limit)
    settled = len(hits) == phrase.top and hits[-1].distance + 1e-9 < found.floor
    if np.isfinite(found.floor) and not settled:
        # the head did not settle it: every path under the K-th estimate found so far
        if len(hits) == phrase.top:
            cut = min(cut, hits[-1].distance * APPROX_SLACK)
        typical = found.typical
        found = _bounded_starts(phrase, sim, sample_rows, region_end, cut, None)
        found.typical = typical
        if rows is not None:
            found.start = rows[found.start]
        hits = _verify_lazily(phrase, index, states, found, clip_of, start_of, limit)
    return [replace(h, confidence=_confidence(h.distance, found.typical)) for h in hits]


# ---- exact mode: a cascade of bounds ------------------------------------------------

#: one sample in this many (and the last) is an anchor of the exact floor
ANCHOR_STEP = 8
#: float32 similarities, and quaternions stored in float32 (a few 1e-7 from unit
#: length), put a computed paper distance at most this far from that of the unit
#: quaternions (the float32 kernel's error is ~1e-7; DENSE_SLACK is the same margin)
FLOOR_SLACK = 1e-5
#: starts of least floor whose paths are bounded and verified first, per hit asked for
FIRST_STARTS_PER_TOP = 32
#: path starts sampled evenly for a typical path's distance (the confidence's unit)
TYPICAL_STARTS = 64
#: up to this many rows the samples' similarities are computed in one thread
PARALLEL_COLUMNS = 32768


@dataclass
class _Geometry:
    """Where each sample may land, from a path's first row: ``pos`` (T, M) per
    tempo (the band variant: none), ``span`` (T,) rows past the first, and the
    least and greatest offset of each sample over every tempo or its band, (M,)."""

    pos: np.ndarray | None
    span: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def _geometry(phrase: Phrase) -> _Geometry:
    if phrase.variant == "band":
        lo, hi = band_windows(phrase)
        return _Geometry(None, np.array([int(hi.max())]), lo.astype(np.int64), hi.astype(np.int64))
    pos = path_offsets(phrase).astype(np.int64)
    return _Geometry(pos, pos.max(axis=1), pos.min(axis=0), pos.max(axis=0))


class _Similarities:
    """Paper similarities of the phrase's samples (M, J, 4) with rows of the index,
    read with the phrase's footing: float64 from one dense product when the archive
    is small (then also the exact cross-spectrum verification reads), else float32
    from the compiled kernel over the index's kept column layout, for the rows asked."""

    def __init__(self, samples: np.ndarray, index: PoseIndex, footing: str):
        self.samples = samples
        self.n_rows = index.states.shape[0]
        self.dense = None
        if samples.shape[0] * self.n_rows <= DENSE_LIMIT:
            self.dense = similarity(samples, index.read_as(footing))
        else:
            self.columns = index.columns_as(footing)
            self._a = np.ascontiguousarray(samples, np.float32)
            self._w = np.full(samples.shape[1], 1.0 / samples.shape[1], np.float32)
        self._all = None

    def of(self, which: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Samples ``which`` against ``rows`` (every row if None; rows past the
        last read as the last). -> (len(which), R)."""
        if self.dense is not None:
            return self.dense[which] if rows is None else \
                self.dense[which][:, np.minimum(rows, self.n_rows - 1)]
        if self._all is not None:
            return self._all[which] if rows is None else \
                self._all[which][:, np.minimum(rows, self.n_rows - 1)]
        if rows is None:
            out = self._kernel(which, self.columns)
            if which.size == self.samples.shape[0]:
                self._all = out
            return out
        if rows.size > self.n_rows // 2 and which.size == self.samples.shape[0]:
            return self.of(which)[:, np.minimum(rows, self.n_rows - 1)]
        return self._kernel(which, np.take(self.columns, np.minimum(rows, self.n_rows - 1), axis=2))

    def _kernel(self, which, columns):
        from .spectra import kernels
        out = np.empty((which.size, columns.shape[2]), np.float32)
        kernel = kernels.paper_similarity_by_columns if columns.shape[2] > PARALLEL_COLUMNS \
            else kernels.paper_similarity_few_columns
        kernel(self._a[which], columns, self._w, out)
        return out


def _anchor_plan(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Anchors (A,): every ANCHOR_STEP-th sample and the last; each anchor's
    samples, those nearest it in time, consecutive from first[a] to first[a + 1]
    (A + 1,); and δ (M,), an upper bound of the metric √D between a sample and its
    anchor: √(D + FLOOR_SLACK), 0 for the anchor itself."""
    m = samples.shape[0]
    anchors = np.unique(np.r_[np.arange(0, m, ANCHOR_STEP), m - 1])
    nearest = np.abs(np.arange(m)[:, None] - anchors[None, :]).argmin(axis=1)   # non-decreasing
    first = np.searchsorted(nearest, np.arange(anchors.size + 1)).astype(np.int64)
    d = 1.0 - np.einsum("mjc,mjc->mj", samples, samples[anchors[nearest]]).__abs__().mean(axis=1)
    delta = np.sqrt(np.maximum(d, 0.0) + FLOOR_SLACK)
    delta[anchors] = 0.0
    return anchors, first, delta


def start_floors(phrase: Phrase, sims: _Similarities, geometry: _Geometry) -> np.ndarray:
    """For every start row g a floor under the mean paper distance of every path
    from g (every tempo of the grid, or any choice of the band variant):
    -> (G − least span,) float64. See :func:`_exact_search` for the proof."""
    from ._phrase_kernel import start_floors as kernel
    anchors, first, delta = _anchor_plan(phrase.samples)
    n_starts = max(0, sims.n_rows - int(geometry.span.min()))
    if n_starts == 0:
        return np.zeros(0)
    # each anchor's window holds those of its samples
    lo = np.minimum.reduceat(geometry.lo, first[:-1]).astype(np.int64)
    hi = np.maximum.reduceat(geometry.hi, first[:-1]).astype(np.int64)
    out = np.zeros(n_starts)
    kernel(np.ascontiguousarray(sims.of(anchors)), first, lo, hi, delta, FLOOR_SLACK, n_starts, out)
    return out / phrase.samples.shape[0] - FLOOR_SLACK


def _start_paths(phrase: Phrase, sims: _Similarities, geometry: _Geometry, starts: np.ndarray,
                 end_of: np.ndarray, limit: float) -> _Candidates:
    """Every path from these start rows that lies inside its clip, with its
    float32 bound (that of :func:`_bounds`) when it is at most ``limit``."""
    from ._phrase_kernel import band_sums, path_sums
    starts = np.asarray(starts, np.int64)
    if starts.size == 0:
        return _Candidates(np.zeros(0, np.intp), starts, np.zeros(0), np.inf, np.inf)
    width = int(geometry.span.max()) + 1
    if starts.size * width < sims.n_rows:
        rows = np.unique((starts[:, None] + np.arange(width)).ravel())
    else:
        cover = np.zeros(sims.n_rows + width + 1, np.int32)
        np.add.at(cover, starts, 1)
        np.add.at(cover, starts + width, -1)
        rows = np.flatnonzero(np.cumsum(cover) > 0)
    col = np.searchsorted(rows, starts)
    sim = np.ascontiguousarray(sims.of(np.arange(phrase.samples.shape[0]), rows))
    m = phrase.samples.shape[0]
    if geometry.pos is None:
        sums = np.empty((starts.size, 1))
        band_sums(sim, col, geometry.lo, geometry.hi, sums[:, 0])
    else:
        sums = np.empty((starts.size, geometry.pos.shape[0]))
        path_sums(sim, col, geometry.pos, sums)
    bound = 1.0 - sums / m - DENSE_SLACK
    inside = starts[:, None] + geometry.span[None, :] < end_of[starts][:, None]
    s, t = np.nonzero(inside & (bound <= limit + 1e-6))
    return _Candidates(t.astype(np.intp), starts[s], bound[s, t], np.inf, np.inf)


def _typical(phrase, sims, geometry, floors, end_of, limit, states) -> float:
    """A typical path's distance in the archive: the median over tempos of the
    median distance of paths from TYPICAL_STARTS evenly spaced starts (those under
    the limit), as :func:`_bounded_starts` reads it from the bounds of every 4096th."""
    valid = np.flatnonzero(np.isfinite(floors))
    if valid.size == 0:
        return np.inf
    starts = np.unique(valid[np.linspace(0, valid.size - 1, min(valid.size, TYPICAL_STARTS))
                             .astype(np.int64)])
    if geometry.pos is None or sims.dense is not None:
        found = _start_paths(phrase, sims, geometry, starts, end_of, limit)
        tempo, distance = found.tempo, found.bound + DENSE_SLACK
    else:   # the distances themselves, straight from the rows: cheaper than their bounds
        from ._phrase_kernel import path_distances as kernel
        inside = starts[:, None] + geometry.span[None, :] < end_of[starts][:, None]
        s, tempo = np.nonzero(inside)
        distance = np.empty(s.size)
        kernel(np.ascontiguousarray(phrase.samples, np.float64), states, starts[s],
               np.ascontiguousarray(geometry.pos[tempo]), distance)
        keep = distance <= limit + 1e-6
        tempo, distance = tempo[keep], distance[keep]
    per_tempo = [np.median(distance[tempo == t]) for t in np.unique(tempo)]
    return float(np.median(per_tempo)) if per_tempo else np.inf


def _exact_search(phrase: Phrase, index: PoseIndex, limit: float, clip_of, start_of,
                  end_of) -> list[Hit]:
    """Exact mode: what a scan of every path in every clip returns, through
    bounds that never exceed a path's mean paper distance D.

    **The floor** (:func:`start_floors`). For unit quaternions the paper joint
    distance is 1 − |q·p| = 1 − cos(θ/2) = 2 sin²(θ/4), θ ∈ [0, π] the angle of
    their relative rotation. θ is a metric on rotations (the geodesic distance),
    and sin(x/4) is increasing and concave on [0, 2π] with sin 0 = 0, so
    subadditive: √(1 − |q·p|) = √2·sin(θ/4) is a metric as well. The whole-body
    √D = ‖(√(wⱼDⱼ))ⱼ‖₂ is the Euclidean norm of per-joint metrics, a metric by
    Minkowski's inequality. So for a sample s, an anchor sample a and a row r,
    √D(s, r) ≥ √D(a, r) − √D(a, s). Computed values carry error: float32
    similarities Ŝ, and float32 quaternions a few 1e-7 off unit length, put every
    computed D within ε = FLOOR_SLACK of the unit quaternions' D. Hence
    √D(a, r) ≥ ℓ(a, r) = √max(0, 1 − Ŝ(a, r) − ε), √D(a, s) ≤ δₛ = √(D₆₄(a, s) + ε)
    (0 when s is the anchor), and the D that verification computes is at least
    max(0, ℓ(a, r) − δₛ)² − ε. A path from start g, at any tempo of the grid or
    any choice of the band variant, puts sample s on a row of
    [g + loₛ, g + hiₛ] (the least and greatest offset of s over the tempos, or
    its band); the floor is non-decreasing in ℓ, so
    floor(g) = meanₛ max(0, min over that window of ℓ(aₛ, ·) − δₛ)² − ε
    is at most the distance of every path from g. It costs the anchors' (one in
    ANCHOR_STEP) similarities with every row and a sliding minimum per sample.

    **The bound** of one path (:func:`_start_paths`): 1 − the mean float32
    similarity of its samples with its rows − DENSE_SLACK, as :func:`_bounds`.

    **The search.** The FIRST_STARTS_PER_TOP·K starts of least floor: their
    paths' bounds, verified in float64 in bound order (:func:`_verify_lazily`).
    If K hits come back and the K-th is nearer than every other start's floor,
    that is the answer: hits are kept best first, so paths farther than the K-th
    change nothing. Otherwise, with the cut at the K-th distance (the limit if
    fewer came), every start whose floor is under the cut and its paths whose
    bound is: every path nearer than the cut is then verified, so when the K-th
    hit is within the cut (or the cut is the limit) the answer is the scan's.
    A kept hit can suppress two that were kept before it (it overlaps both), so
    the K-th may land past the cut: then the cut widens and the step repeats."""
    geometry = _geometry(phrase)
    sims = _Similarities(phrase.samples, index, phrase.footing)
    floors = start_floors(phrase, sims, geometry)
    g = np.arange(floors.size)
    floors[g + int(geometry.span.min()) >= end_of[g]] = np.inf     # no path inside one clip
    states = index.read_as(phrase.footing)
    typical = _typical(phrase, sims, geometry, floors, end_of, limit, states)
    dense = sims.dense

    def verify(starts, cut):
        found = _start_paths(phrase, sims, geometry, starts, end_of, cut)
        return _verify_lazily(phrase, index, states, found, clip_of, start_of, limit, dense)

    first = min(floors.size, FIRST_STARTS_PER_TOP * phrase.top)
    if first == 0:
        return []
    order = np.argpartition(floors, first - 1) if first < floors.size else np.arange(floors.size)
    head = order[:first]
    head = head[np.isfinite(floors[head])]
    rest = floors[order[first:]].min() if first < floors.size else np.inf
    hits = verify(np.sort(head), limit)
    if not (len(hits) == phrase.top and hits[-1].distance + 1e-9 < rest) and np.isfinite(rest):
        cut = min(limit, hits[-1].distance) if len(hits) == phrase.top else limit
        while True:
            hits = verify(np.flatnonzero(floors <= cut + 1e-9), cut)
            if cut >= limit or (len(hits) == phrase.top and hits[-1].distance <= cut):
                break
            cut = min(limit, 2.0 * cut + 1e-4)
    return [replace(h, confidence=_confidence(h.distance, typical)) for h in hits]


def _confidence(distance: float, typical: float) -> float:
    if not np.isfinite(typical) or typical <= 0:
        return 0.0
    return float(np.clip(1.0 - distance / typical, 0.0, 1.0))


def _verify_lazily(phrase, index, states, found: _Candidates, clip_of, start_of, limit, dense=None):
    """Exact distances in order of bound, stopping once the top K cannot change:
    every unverified candidate's distance is at least its bound, which exceeds
    the K-th kept distance (for approximate mode, the same rule on estimates)."""
    verified: list[tuple] = []
    hits: list[Hit] = []
    done, next_check = 0, 1
    most = 8192 if phrase.variant == "paths" else 1024
    # small batches first: the K best usually lie among the first few hundred
    chunk = min(most, 32 * phrase.top)
    bounds = found.bound
    total = bounds.size
    if total == 0:
        return hits
    # the order only decides when to stop, never the result: a partial sort first
    head = min(total, 8 * most)
    order = np.argpartition(bounds, head - 1)[:head] if head < total else np.arange(total)
    order = order[np.argsort(bounds[order])]
    lo = 0
    while lo < order.size:
        if len(hits) == phrase.top and bounds[order[lo]] > hits[-1].distance + 1e-9:
            break
        batch = order[lo:lo + chunk]
        lo += chunk
        chunk = min(most, 2 * chunk)
        if lo >= order.size and order.size < total:   # the head was not enough
            rest = np.setdiff1d(np.arange(total), order, assume_unique=True)
            order = np.concatenate([order, rest[np.argsort(bounds[rest])]])
        verified.append(_verify(phrase, states, found.tempo[batch], found.start[batch], limit, dense))
        done += 1
        # re-rank after each small batch, then now and then: O(n log n) in all
        if batch.size < most or done == next_check or lo >= order.size:
            next_check *= 2
            hits = _ranked(phrase, index, verified, clip_of, start_of)
    return _ranked(phrase, index, verified, clip_of, start_of)


def _verify(phrase, states, tempo_idx, starts, limit, dense=None):
    """Exact distances of candidate paths, those under the limit:
    (tempo, first row, span, distance) arrays."""
    if phrase.variant == "band":
        d, first, last = band_distances(phrase, states, starts, dense)
        length = phrase.offsets[-1] * ANALYSIS_FPS
        tempo = length / np.maximum(last - first, 1)
        first, span = starts + first, last - first
    else:
        pos = path_offsets(phrase)
        if dense is None and isinstance(states, (np.ndarray, _ReadRows)):
            from ._phrase_kernel import path_distances as kernel
            d = np.empty(starts.size)
            rows, first = (states, starts) if isinstance(states, np.ndarray) else \
                (states.read, states.position(starts))
            kernel(np.ascontiguousarray(phrase.samples, np.float64), rows,
                   np.asarray(first, np.int64), np.ascontiguousarray(pos[tempo_idx], np.int64), d)
        else:
            d = path_distances(phrase, states, pos, tempo_idx, starts, dense)
        tempo = np.asarray(phrase.tempos)[tempo_idx]
        first, span = starts, pos[tempo_idx].max(axis=1)
    good = np.flatnonzero(d <= limit)
    return tempo[good], first[good], span[good], d[good]


def _ranked(phrase, index, verified, clip_of, start_of) -> list[Hit]:
    if not verified or sum(v[0].size for v in verified) == 0:
        return []
    tempo, rows, span, dist = (np.concatenate([v[k] for v in verified]) for k in range(4))
    return _greedy(phrase, index, clip_of[rows], tempo, rows - start_of[rows], span, dist)
