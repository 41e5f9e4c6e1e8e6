"""Recurrences: every window of a clip against every place of another clip (or of
itself), plain, mirrored, reversed and mirrored-reversed, at a grid of tempos
(pure; arrays in, arrays out).

States are poses at the analysis rate, (N, J, 4) unit quaternions (the pose
index's rows). A *window* is W consecutive rows [i, i + W) of the query clip; a
*path* through the target clip at tempo τ visits rows j + round(m/τ) for
m = 0..W−1 (reversed: j + span − round(m/τ), span = round((W−1)/τ)), and its
distance is the mean paper distance 1 − Σⱼ|q·p|/J of the window's samples
(mirrored for a mirrored relation) to the rows it visits. A window *matches* a
place when that distance is at most ``limit``.

What is kept for each query window and target clip, so the match set is small
and defined without reference to how it was computed:

* only windows that move: a window whose samples lie on average within the limit
  of its own middle pose would match any held pose near it (that is stillness,
  a motif of its own, not a phrase);
* for each target start j, the best relation and tempo (first in table order on
  a tie);
* in the query's own clip, only places that do not overlap the window;
* of the starts left under the limit, best first, those whose visited rows do
  not overlap a better one's (each repeat once, at its best alignment).

The pruning is exact (tests/naive_discovery.py scans every pair). Windows are
summarised by piecewise means of the chordal embedding (PAA): for a match,
Σₘ‖e(aₘ) − e(bₘ)‖² = 2W(1 − mean chordal similarity) ≤ 2W(1 − (1 − limit)²)
(the chordal similarity is at least the square of the paper one, by Jensen), and
Σ_blocks Bₖ‖ēₖ − f̄ₖ‖² never exceeds the left side. Each path start keeps the
mean of its summaries over every tempo and the radius that holds them all, so
one matrix product per relation (BLAS) rules out every (window, start) pair
further apart than that bound plus the radius; the pairs left are scanned
exactly, in tiles, by a compiled kernel (float64) that stops a path as soon as
its distance so far exceeds what a kept path may have.

The product is made small without weakening the bound much: each block's
summary x is split by an orthonormal basis V (the archive's leading principal
directions, :func:`pruning_basis`) into its projection Vᵀx and the length r of
what is left, and since ‖Q(x − c)‖ ≥ |‖Qx‖ − ‖Qc‖| for the projector Q = I − VVᵀ,
‖x − c‖² ≥ ‖Vᵀ(x − c)‖² + Σ_blocks (r_x − r_c)². That is one product of the
vectors (Vᵀx, r) per block, with the full ‖x‖², so the pruning stays exact
whatever the basis; the basis changes the speed only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from .errors import ParameterError
from .kinematics import mirror_states
from .spectra.metrics import distance_from_angle, embed, mirror_embedding_permutation


@dataclass(frozen=True)
class Relation:
    """How a recurrence relates to the phrase it repeats."""

    code: int
    name: str
    mirrored: bool
    reversed: bool
    help: str


#: The one table of relations: their code is 2·mirrored + reversed, so composing
#: two relations is the exclusive or of their codes.
RELATION_TABLE: tuple[Relation, ...] = (
    Relation(0, "plain", False, False, "the same phrase again, the same side leading"),
    Relation(1, "reversed", False, True, "the phrase played backwards"),
    Relation(2, "mirrored", True, False, "the phrase on the other side (left and right swapped)"),
    Relation(3, "mirrored-reversed", True, True, "the other side, played backwards"),
)
RELATIONS: dict[str, Relation] = {r.name: r for r in RELATION_TABLE}
RELATION_NAMES: tuple[str, ...] = tuple(r.name for r in RELATION_TABLE)


def relation_name(code: int) -> str:
    return RELATION_TABLE[int(code)].name


def compose_relations(first: int, second: int) -> int:
    """The relation of C to A, from that of B to A and of C to B."""
    return int(first) ^ int(second)


def parse_relations(text: str | None) -> tuple[str, ...]:
    """'plain,mirrored' -> ('plain', 'mirrored'), in table order; None: all."""
    if text is None or text.strip() == "":
        return RELATION_NAMES
    names = [t.strip() for t in text.split(",") if t.strip()]
    unknown = [n for n in names if n not in RELATIONS]
    if unknown:
        raise ParameterError(f"unknown relation {unknown[0]!r}; choose from {', '.join(RELATION_NAMES)}")
    return tuple(n for n in RELATION_NAMES if n in names)


#: safety margin of the float32 summaries' bound (relative errors are ~1e-6)
_SUMMARY_SLACK = 1e-3


@dataclass(frozen=True)
class RecurrenceParams:
    """What counts as a recurrence: window length (analysis rows), tempo grid,
    relations searched, the distance limit; tile and block sizes of the pruning
    (they change the speed, never the result)."""

    window: int
    tempos: tuple[float, ...] = (1.0,)
    relations: tuple[str, ...] = RELATION_NAMES
    max_deg: float = 15.0
    tile: int = 32
    blocks: int = 2
    basis_dims: int = 24
    tempo_groups: int = 2

    def __post_init__(self):
        if self.window < 4:
            raise ParameterError(f"a window needs at least 4 analysis rows, got {self.window}")
        if not (0 < self.max_deg < 180):
            raise ParameterError(f"max distance must be between 0 and 180 degrees, got {self.max_deg}")
        if not self.tempos or any(not (0.2 <= t <= 5) for t in self.tempos):
            raise ParameterError(f"tempos must lie between 0.2 and 5, got {self.tempos}")
        for r in self.relations:
            if r not in RELATIONS:
                raise ParameterError(f"unknown relation {r!r}; choose from {', '.join(RELATION_NAMES)}")
        if not self.relations:
            raise ParameterError("no relation to search")
        if self.tempo_groups not in (1, 2, 4):
            raise ParameterError(f"tempo groups must be 1, 2 or 4, got {self.tempo_groups}")

    @property
    def limit(self) -> float:
        return float(distance_from_angle(self.max_deg))

    @property
    def codes(self) -> np.ndarray:
        return np.array([RELATIONS[r].code for r in self.relations], dtype=np.int64)

    @property
    def groups(self) -> int:
        return max(1, min(self.tempo_groups, len(self.tempos)))

    @property
    def tempo_group(self) -> np.ndarray:
        """The group of each tempo (neighbouring tempos together): (T,) int64."""
        return (np.arange(len(self.tempos)) * self.groups) // len(self.tempos)

    @property
    def flag_type(self):
        return np.uint8 if 4 * self.groups <= 8 else np.uint16


def path_positions(window: int, tempos) -> tuple[np.ndarray, np.ndarray]:
    """Row offsets of a path's samples from its first row, per tempo and
    direction: (positions (2, T, W) [forward, reversed], spans (T,))."""
    m = np.arange(window, dtype=np.float64)
    fwd = np.rint(m[None, :] / np.asarray(tempos, dtype=np.float64)[:, None]).astype(np.int64)
    spans = fwd[:, -1].copy()
    rev = spans[:, None] - fwd
    return np.stack([fwd, rev]), spans


def moving_windows(states: np.ndarray, window: int, limit: float) -> np.ndarray:
    """Which windows move: mean paper distance of the samples to the window's middle
    sample above the limit. states (N, J, 4) -> (max(N − W + 1, 0),) bool."""
    n = states.shape[0] - window + 1
    if n <= 0:
        return np.zeros(0, bool)
    q = np.asarray(states, dtype=np.float64)
    mid = q[window // 2: window // 2 + n]
    acc = np.zeros(n)
    for m in range(window):
        acc += np.abs(np.einsum("njc,njc->nj", q[m:m + n], mid)).mean(axis=1)
    return 1.0 - acc / window > limit


# ---- the summaries (PAA of the chordal embedding) ---------------------------------
def _block_of(window: int, blocks: int) -> np.ndarray:
    return (np.arange(window) * blocks) // window


def _paa(e: np.ndarray, offsets: np.ndarray, starts: int, window: int, blocks: int) -> np.ndarray:
    """√Bₖ · mean of e[s + offsets[m]] over the samples m of block k, for s < starts.
    e (R, D) -> (starts, blocks·D) float32."""
    block = _block_of(window, blocks)
    d = e.shape[1]
    out = np.zeros((starts, blocks, d), np.float32)
    for m in range(window):
        out[:, block[m]] += e[offsets[m]:offsets[m] + starts]
    sizes = np.bincount(block, minlength=blocks).astype(np.float32)
    out /= np.sqrt(sizes)[None, :, None]
    return out.reshape(starts, blocks * d)


def pruning_basis(states_list, twins, dims: int) -> np.ndarray:
    """An orthonormal basis of the ``dims`` leading directions of the chordal
    embedding's second moment over these clips and their mirror images (the
    pruning's product is taken in it; any basis keeps the pruning exact).
    states_list: iterable of (N, J, 4) -> (10·J, dims) float64."""
    moment = None
    for states in states_list:
        e = embed(np.asarray(states, dtype=np.float32), dtype=np.float32).astype(np.float64)
        m = e.T @ e
        moment = m if moment is None else moment + m
    if moment is None:
        raise ParameterError("no clip to take a pruning basis from")
    index, sign = mirror_embedding_permutation(twins)
    moment = moment + (sign[:, None] * moment[np.ix_(index, index)] * sign[None, :])
    values, vectors = np.linalg.eigh(moment)
    dims = max(1, min(int(dims), vectors.shape[1]))
    return np.ascontiguousarray(vectors[:, ::-1][:, :dims])


def _reduced(x: np.ndarray, basis: np.ndarray, blocks: int) -> np.ndarray:
    """Per block, (Vᵀxₖ, ‖xₖ − VVᵀxₖ‖): (n, blocks·D) -> (n, blocks·(dims + 1)) float32,
    computed in float64 (the residual's length is a difference of near-equal sizes)."""
    n = x.shape[0]
    xb = np.asarray(x, dtype=np.float64).reshape(n, blocks, x.shape[1] // blocks)
    p = xb @ basis
    rest = np.sqrt(np.maximum(np.einsum("nbd,nbd->nb", xb, xb) - np.einsum("nbk,nbk->nb", p, p), 0.0))
    return np.concatenate([p, rest[..., None]], axis=2).reshape(n, blocks * (basis.shape[1] + 1)).astype(np.float32)


@dataclass
class ClipSummary:
    """What the pruning knows of one clip, computed once and used against every
    other clip: each window's PAA vector (and its mirror image's), and at each
    path start the mean PAA vector over the tempos of each group of neighbouring
    tempos with the radius that holds them all, forward and reversed; the vectors reduced in the pruning basis
    (module docstring), R = blocks·(basis dims + 1), with their full squared lengths."""

    rows: int
    moving: np.ndarray        # (windows,) bool
    windows: np.ndarray       # (windows, R) float32
    mirrored: np.ndarray      # (windows, R) float32
    starts: np.ndarray        # (2, G, rows, R) float32: forward, reversed; per tempo group
    radii: np.ndarray         # (2, G, rows) float32 (−1: no path of the group starts there)
    window_norms: np.ndarray  # (2, windows) float32: ‖x‖² of plain, mirrored
    start_norms: np.ndarray   # (2, G, rows) float32: ‖c‖²
    basis: np.ndarray         # (10·J, dims) the reduction's basis


def summarise_clip(states: np.ndarray, twins: np.ndarray, params: RecurrenceParams,
                   basis: np.ndarray) -> ClipSummary:
    """The clip's summaries for the pruning. states (N, J, 4); basis (10·J, dims)
    from :func:`pruning_basis`, the same for every clip compared."""
    w, k = params.window, params.blocks
    n = states.shape[0]
    e = embed(np.asarray(states, dtype=np.float32), dtype=np.float32)
    d = e.shape[1]
    moving = moving_windows(states, w, params.limit)
    u = _paa(e, np.arange(w), moving.size, w, k) if moving.size else np.zeros((0, k * d), np.float32)
    index, sign = mirror_embedding_permutation(twins)
    full_index = (np.arange(k)[:, None] * d + index[None, :]).ravel()
    um = u[:, full_index] * np.tile(sign, k).astype(np.float32)
    pos, spans = path_positions(w, params.tempos)
    groups, group_of = params.groups, params.tempo_group
    centres = np.zeros((2, groups, n, k * d), np.float32)
    radii = np.full((2, groups, n), -1.0, np.float32)
    for direction in range(2):
        for g in range(groups):
            centres[direction, g], radii[direction, g] = _group_centre(
                e, [pos[direction, t] for t in np.flatnonzero(group_of == g)], n, w, k)
    norms = lambda x: np.einsum("ij,ij->i", x, x, dtype=np.float64).astype(np.float32)  # noqa: E731
    reduced = np.stack([np.stack([_reduced(c, basis, k) for c in cs]) for cs in centres])
    start_norms = np.stack([np.stack([norms(c) for c in cs]) for cs in centres])
    return ClipSummary(n, moving, _reduced(u, basis, k), _reduced(um, basis, k), reduced, radii,
                       np.stack([norms(u), norms(um)]), start_norms, basis)


def _group_centre(e, offsets_list, n, w, k):
    """At each start, the mean of the paths' summaries over these tempos' offsets
    and the radius that holds them all (−1 where none fits). -> (n, k·D), (n,)."""
    centre = np.zeros((n, k * e.shape[1]), np.float32)
    variants = [(n - int(o.max()), o) for o in offsets_list]      # o.max(): the span
    variants = [(starts, _paa(e, o, starts, w, k)) for starts, o in variants if starts > 0]
    if not variants:
        return centre, np.full(n, -1.0, np.float32)
    count = np.zeros(n, np.float32)
    for starts, v in variants:
        centre[:starts] += v
        count[:starts] += 1
    live = count > 0
    centre[live] /= count[live, None]
    radius = np.zeros(n, np.float32)
    for starts, v in variants:
        np.maximum(radius[:starts], np.linalg.norm(v - centre[:starts], axis=1), out=radius[:starts])
    return centre, np.where(live, radius, -1.0).astype(np.float32)


def _match_bound(window: int, limit: float) -> float:
    """Largest PAA distance a match can have (module docstring)."""
    return float(np.sqrt(2.0 * window * (1.0 - (1.0 - limit) ** 2))) * (1 + _SUMMARY_SLACK) + _SUMMARY_SLACK


#: rows of windows compared with every start at once (bounds the filter's memory)
_FILTER_ROWS = 2048


@njit(cache=True, nogil=True)
def _mark(gram, qn, cn, reach, moving, lo, bit, flags):  # pragma: no cover - compiled
    """flags[lo + r, c] |= bit where ‖q_r − c_c‖² = qn + cn − 2·gram ≤ reach[c]
    (without a branch, so that the loop is vectorised)."""
    n = gram.shape[1]
    zero = bit - bit
    for r in range(gram.shape[0]):
        if not moving[lo + r]:
            continue
        q = qn[lo + r]
        g = gram[r]
        out = flags[lo + r]
        for c in range(n):
            out[c] |= bit if q + cn[c] - np.float32(2.0) * g[c] <= reach[c] else zero


def candidate_flags(qa: ClipSummary, tb: ClipSummary, params: RecurrenceParams) -> np.ndarray:
    """For every (window of A, start in B): bit r·G + g set when relation code r
    may match there at a tempo of group g (the PAA bound, module docstring).
    -> (windows, rows) uint8 (uint16 for 4 groups)."""
    if qa.basis is not tb.basis and not np.array_equal(qa.basis, tb.basis):
        raise ParameterError("the two clips were summarised in different pruning bases")
    bound = _match_bound(params.window, params.limit)
    groups = params.groups
    flags = np.zeros((qa.windows.shape[0], tb.rows), params.flag_type)
    if flags.size == 0:
        return flags
    qn = {False: qa.window_norms[0], True: qa.window_norms[1]}
    gram = np.empty((min(_FILTER_ROWS, flags.shape[0]), tb.rows), np.float32)
    for code in params.codes:
        rel = RELATION_TABLE[code]
        vectors = qa.mirrored if rel.mirrored else qa.windows
        direction = int(rel.reversed)
        for g in range(groups):
            centres, radii = tb.starts[direction, g], tb.radii[direction, g]
            cn = tb.start_norms[direction, g]
            reach = np.where(radii >= 0, (bound + radii) ** 2, -1.0).astype(np.float32)
            bit = flags.dtype.type(1 << (int(code) * groups + g))
            for lo in range(0, vectors.shape[0], _FILTER_ROWS):
                hi = min(lo + _FILTER_ROWS, vectors.shape[0])
                block = gram[:hi - lo]
                np.matmul(vectors[lo:hi], centres.T, out=block)
                _mark(block, qn[rel.mirrored], cn, reach, qa.moving, lo, bit, flags)
    return flags


# ---- the exact scan of surviving tiles -----------------------------------------------
@njit(cache=True, nogil=True)
def _scan_tiles(a, am, bt, flags, tile, window, pos, spans, group, groups, moving, same,
                limit, out_i, out_j, out_code, out_tempo, out_d):  # pragma: no cover - compiled
    # flags (windows, rows): bit code·groups + g, the relations and tempo groups the
    # pruning left at each pair; bt (J, 4, rows): B's states, rows innermost, so the
    # similarity's inner loop runs along B's rows (vectorised)
    na, nj_, _ = a.shape
    nb = bt.shape[2]
    n_windows = moving.shape[0]
    nt = spans.shape[0]
    max_span = 0
    for t in range(nt):
        if spans[t] > max_span:
            max_span = spans[t]
    rows_q = tile + window - 1
    rows_t = tile + max_span
    group_mask = (1 << groups) - 1
    side_mask0 = (1 << (2 * groups)) - 1
    side_mask1 = side_mask0 << (2 * groups)
    sim = np.zeros((2, rows_q, rows_t))
    count = 0
    n_qt = (n_windows + tile - 1) // tile
    n_tt = (nb + tile - 1) // tile
    for p in range(n_qt * n_tt):
        i0 = (p // n_tt) * tile
        j0 = (p % n_tt) * tile
        f = 0
        for ii in range(min(tile, n_windows - i0)):
            for jj in range(min(tile, nb - j0)):
                f |= flags[i0 + ii, j0 + jj]
        if f == 0:
            continue
        ri = min(rows_q, na - i0)
        rj = min(rows_t, nb - j0)
        for side in range(2):
            if side == 0 and (f & side_mask0) == 0:
                continue
            if side == 1 and (f & side_mask1) == 0:
                continue
            src = a if side == 0 else am
            for r in range(ri):
                row = sim[side, r]
                for c in range(rj):
                    row[c] = 0.0
                for k in range(nj_):
                    a0 = src[i0 + r, k, 0]
                    a1 = src[i0 + r, k, 1]
                    a2 = src[i0 + r, k, 2]
                    a3 = src[i0 + r, k, 3]
                    b0 = bt[k, 0]
                    b1 = bt[k, 1]
                    b2 = bt[k, 2]
                    b3 = bt[k, 3]
                    for c in range(rj):
                        row[c] += abs(a0 * b0[j0 + c] + a1 * b1[j0 + c] + a2 * b2[j0 + c]
                                      + a3 * b3[j0 + c])
                for c in range(rj):
                    row[c] /= nj_
        for ii in range(tile):
            i = i0 + ii
            if i >= n_windows or not moving[i]:
                continue
            for jj in range(tile):
                j = j0 + jj
                if j >= nb:
                    break
                fij = np.int64(flags[i, j])
                if fij == 0:
                    continue
                best = 2.0
                best_code = -1
                best_t = -1
                for code in range(4):
                    if (fij >> (code * groups)) & group_mask == 0:
                        continue
                    side = code >> 1
                    direction = code & 1
                    for t in range(nt):
                        if (fij >> (code * groups + group[t])) & 1 == 0:
                            continue
                        span = spans[t]
                        if j + span >= nb:
                            continue
                        if same and j <= i + window - 1 and i <= j + span:
                            continue
                        # every sample's distance is at least 0 (up to rounding): stop once
                        # the distance so far exceeds what a kept path may have in all
                        budget = min(best, limit) * window + 1e-9
                        lost = 0.0
                        for m in range(window):
                            lost += 1.0 - sim[side, ii + m, jj + pos[direction, t, m]]
                            if lost > budget:
                                break
                        if lost > budget:
                            continue
                        dist = lost / window
                        if dist < best:
                            best = dist
                            best_code = code
                            best_t = t
                if best_code >= 0 and best <= limit:
                    if count < out_i.shape[0]:
                        out_i[count] = i
                        out_j[count] = j
                        out_code[count] = best_code
                        out_tempo[count] = best_t
                        out_d[count] = best
                    count += 1
    return count


@njit(cache=True, nogil=True)
def _keep_apart(i, j, span, order, keep):  # pragma: no cover - compiled
    """Best first within each query window (order sorts by window, then distance):
    keep a start when its rows overlap no kept start's."""
    n = order.shape[0]
    lo = 0
    while lo < n:
        hi = lo
        while hi < n and i[order[hi]] == i[order[lo]]:
            hi += 1
        for a in range(lo, hi):
            x = order[a]
            ok = True
            for b in range(lo, a):
                y = order[b]
                if keep[y] and j[x] <= j[y] + span[y] and j[y] <= j[x] + span[x]:
                    ok = False
                    break
            keep[x] = ok
        lo = hi


@dataclass
class PairMatches:
    """Matches of the windows of clip A at places of clip B: parallel arrays, sorted
    by window, then distance, then place."""

    window_row: np.ndarray     # i: first row of A's window
    place_row: np.ndarray      # j: first row of the path in B
    span: np.ndarray           # rows from the path's first to its last, minus nothing: last − first
    relation: np.ndarray       # relation code
    tempo: np.ndarray          # float: B's phrase is this many times as fast
    distance: np.ndarray       # mean paper distance
    pairs: int = 0             # (moving window, start) pairs there were
    scanned: int = 0           # of them, those the pruning left to the exact scan

    @classmethod
    def empty(cls, pairs: int = 0) -> "PairMatches":
        z = np.zeros(0, np.int64)
        return cls(z, z.copy(), z.copy(), z.copy(), np.zeros(0), np.zeros(0), pairs, 0)

    def __len__(self) -> int:
        return int(self.window_row.size)


def pair_matches(a: np.ndarray, summary_a: ClipSummary, b: np.ndarray, summary_b: ClipSummary,
                 twins: np.ndarray, params: RecurrenceParams, same: bool) -> PairMatches:
    """Every match of a window of A at a place of B (the module docstring's rules).
    a (Na, J, 4), b (Nb, J, 4); ``same``: A and B are one clip."""
    pos, spans = path_positions(params.window, params.tempos)
    pairs = int(summary_a.moving.sum()) * b.shape[0]
    flags = candidate_flags(summary_a, summary_b, params)
    scanned = int(np.count_nonzero(flags))
    h = params.tile
    if scanned == 0:
        return PairMatches.empty(pairs)
    a64 = np.ascontiguousarray(a, dtype=np.float64)
    am = np.ascontiguousarray(mirror_states(a64, twins))
    bt = np.ascontiguousarray(np.asarray(b, dtype=np.float64).transpose(1, 2, 0))
    capacity = max(1024, scanned)     # at most one match per (window, start)
    while True:
        buffers = (np.empty(capacity, np.int64), np.empty(capacity, np.int64),
                   np.empty(capacity, np.int64), np.empty(capacity, np.int64), np.empty(capacity))
        count = _scan_tiles(a64, am, bt, flags, h, params.window, pos, spans,
                            params.tempo_group, params.groups, summary_a.moving, same,
                            params.limit, *buffers)
        if count <= capacity:
            break
        capacity = count
    i, j, code, t, d = (x[:count] for x in buffers)
    span = spans[t]
    order = np.lexsort((j, d, i))
    keep = np.zeros(count, np.bool_)
    _keep_apart(i, j, span, order, keep)
    order = order[keep[order]]
    tempos = np.asarray(params.tempos, dtype=np.float64)
    return PairMatches(i[order], j[order], span[order], code[order], tempos[t[order]], d[order],
                       pairs, scanned)
