"""Splice points: frames where one clip can continue into another (or into its
mirror image) without a visible jump. Pure array code, plus one adapter that
takes two clips (:func:`clip_splice_points`).

The measure is the paper's distance between states, heading-free (the root's
twist about the vertical is dropped, so clips compare whatever way they face),
averaged over a short window along the diagonal of the cross-distance
``D_AB = 1 − Z_AB``::

    W[i, j] = mean(D_AB[i + k, j + k] for k in −w..w)

A small ``W[i, j]`` says the *motions* around frame i of A and frame j of B
agree, not only the poses, so their velocities match too. ``W`` is defined where
the window fits in both clips (``w <= i < Na − w``, ``w <= j < Nb − w``).

A splice point is a local minimum of ``W``: not larger than any of its eight
neighbours, all of which are defined; under a threshold; and, among minima
closer than ``min_separation`` frames (in both i and j), only the lowest is kept
(greedy, lowest first, ties broken by (i, j)). Against the mirror image B* the
same search on ``D*_AB = 1 − Z*_AB`` finds where a step with one foot can go on
as the other foot's step. Distances are reported as equivalent angles in degrees
(``θ = 2·arccos(1 − W)`` for the paper metric).

Frames are 0-based. Transition (i → j) means: frame j of B may replace frame i of
A, i.e. play A up to frame i − 1 and go on from frame j of B; the windows
around i and j are where the two are blended (:mod:`bmsdb.motion_graph`).

Cost: the cross-spectrum is computed in bands of rows (with a halo of the
window), so memory stays at ``band × Nb`` values whatever the clip lengths;
the diagonal mean is a running sum (O(1) per cell whatever the window).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from .errors import ParameterError, SkeletonError
from .kinematics import mirror_permutation
from .spectra.matrices import bilateral_spectra, similarity
from .spectra.metrics import check_pair, distance_from_angle, equivalent_angle

#: Defaults (seconds and degrees) of :func:`clip_splice_points` and the CLI.
DEFAULT_WINDOW_S = 1.0 / 3.0   # the whole window, 2w + 1 frames: w = 20 at 120 fps
DEFAULT_THRESHOLD_DEG = 15.0   # walks of one subject meet at 3-8°, their mirrors at 11-14°
DEFAULT_MIN_SEPARATION_S = 0.2  # minima closer than this in both clips count as one
DEFAULT_MIN_JUMP_S = 0.5       # within one clip, skip transitions to nearby frames
#: Rows of the cross-spectrum held at once (plus the window's halo).
DEFAULT_BAND = 256


# ---- compiled kernels ----------------------------------------------------------

@njit(cache=True, nogil=True)
def _diagonal_box_mean(d, w, offset, sign, out):  # pragma: no cover - compiled
    """out[i, j] = offset + sign·mean(d[i+k, j+k], k = −w..w) where the window
    fits, NaN elsewhere (offset 1, sign −1 turns a similarity into a distance).

    Row by row with running sums: the sum at (i, j) is the sum at (i − 1, j − 1)
    plus the cell entering the window minus the one leaving it, so every row
    reads contiguous memory and each cell costs two loads whatever the window.
    The first column, and every row after ``restart`` rows, is summed afresh so
    rounding cannot drift. (Serial: at band sizes, threads cost more than they
    save on a busy machine.)
    """
    n, m = d.shape
    size = 2 * w + 1
    restart = 64
    out[:, :] = np.nan
    if n < size or m < size:
        return
    prev = np.empty(m)
    cur = np.empty(m)
    for i in range(w, n - w):
        fresh = (i - w) % restart == 0
        for j in range(w, m - w):
            if fresh or j == w:
                s = 0.0
                for k in range(-w, w + 1):
                    s += d[i + k, j + k]
            else:
                s = prev[j - 1] + d[i + w, j + w] - d[i - w - 1, j - w - 1]
            cur[j] = s
            out[i, j] = offset + sign * (s / size)
        prev, cur = cur, prev


@njit(cache=True, nogil=True)
def _minimum_mask(values, threshold, row0, row1, row_offset, exclude_within, mask):  # pragma: no cover
    """mask[i, j] = 1 where values[i, j] <= threshold, is finite, is outside the
    excluded band |(i + row_offset) − j| < exclude_within, and is <= each of its
    eight neighbours, all finite and outside the band too. Rows row0..row1 only."""
    n, m = values.shape
    mask[:, :] = 0
    for i in range(max(row0, 1), min(row1, n - 1)):
        for j in range(1, m - 1):
            v = values[i, j]
            if not (v <= threshold):  # also False for NaN
                continue
            if exclude_within > 0 and abs(i + row_offset - j) < exclude_within + 2:
                # the cell or a neighbour may be in the band: check them one by one
                near = False
                for di in range(-1, 2):
                    for dj in range(-1, 2):
                        if abs(i + di + row_offset - (j + dj)) < exclude_within:
                            near = True
                if near:
                    continue
            ok = True
            for di in range(-1, 2):
                for dj in range(-1, 2):
                    if not (values[i + di, j + dj] >= v):  # NaN neighbours fail too
                        ok = False
                        break
                if not ok:
                    break
            if ok:
                mask[i, j] = 1


# ---- pure array functions --------------------------------------------------------

def diagonal_window_mean(distance, half_window: int) -> np.ndarray:
    """The box filter along diagonals: ``W[i, j] = mean(D[i+k, j+k], k = −w..w)``,
    NaN where the window leaves the matrix. (Na, Nb) -> (Na, Nb) float64."""
    d = np.ascontiguousarray(distance, dtype=np.float64)
    if d.ndim != 2:
        raise ParameterError(f"a cross-distance is a 2-D array, got shape {d.shape}")
    w = _check_half_window(half_window)
    out = np.empty_like(d)
    _diagonal_box_mean(d, w, 0.0, 1.0, out)
    return out


def local_minima(values, threshold: float, *, exclude_within: int = 0,
                 row_offset: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Cells not larger than their eight neighbours (all finite), under ``threshold``:
    (rows, cols), row-major. ``exclude_within`` > 0 treats cells with
    ``|i + row_offset − j| < exclude_within`` as undefined (a clip against itself)."""
    v = np.ascontiguousarray(values, dtype=np.float64)
    mask = np.empty(v.shape, dtype=np.uint8)
    _minimum_mask(v, float(threshold), 0, v.shape[0], int(row_offset), int(exclude_within), mask)
    return np.nonzero(mask)


def separated(rows, cols, values, min_separation: int, top: int | None = None) -> np.ndarray:
    """Greedy selection, lowest value first (ties by row, then column): keep a point
    unless a kept one lies closer than ``min_separation`` in both coordinates.
    Returns the kept indices into the inputs, lowest first; at most ``top``."""
    rows, cols = np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    order = np.lexsort((cols, rows, values))
    cell = max(int(min_separation), 1)
    grid: dict[tuple[int, int], list[int]] = {}  # kept points by cell of the grid
    kept: list[int] = []
    for k in order:
        if top is not None and len(kept) >= top:
            break
        r, c = int(rows[k]), int(cols[k])
        gr, gc = r // cell, c // cell
        clash = False
        for nr in (gr - 1, gr, gr + 1):
            for nc in (gc - 1, gc, gc + 1):
                for other in grid.get((nr, nc), ()):
                    if abs(int(rows[other]) - r) < min_separation and \
                            abs(int(cols[other]) - c) < min_separation:
                        clash = True
                        break
        if not clash:
            kept.append(int(k))
            grid.setdefault((gr, gc), []).append(int(k))
    return np.array(kept, dtype=np.int64)


@dataclass(frozen=True)
class SplicePoints:
    """Splice points of A into B (and B*): parallel arrays, lowest distance first.
    ``from_frames`` in A, ``to_frames`` in B, ``mirrored`` True where the target is
    B's mirror image, ``distance_deg`` the windowed distance as an equivalent angle."""

    from_frames: np.ndarray
    to_frames: np.ndarray
    mirrored: np.ndarray
    distance_deg: np.ndarray

    def __len__(self) -> int:
        return int(self.from_frames.shape[0])


def find_splice_points(qa, qb, *, half_window: int, threshold_deg: float,
                       min_separation: int, twins=None, mirrored: bool = False,
                       exclude_within: int = 0, top: int | None = None,
                       metric: str = "paper", weights=None, band: int = DEFAULT_BAND,
                       progress=None) -> SplicePoints:
    """Splice points from states A (Na, J, 4) into states B (Nb, J, 4).

    ``mirrored`` also searches A against the mirror image of B (needs ``twins``,
    the mirror permutation). ``exclude_within`` (frames) leaves out cells near
    the identity axis (for a clip against itself: i → i is no transition).
    ``progress(done, total, what)`` is called after each band of rows.
    """
    qa, qb = check_pair(qa, qb)
    w = _check_half_window(half_window)
    for what, value in (("min_separation", min_separation), ("band", band)):
        if not (isinstance(value, (int, np.integer)) and value >= 1):
            raise ParameterError(f"{what} must be a positive whole number of frames, got {value!r}")
    if top is not None and not (isinstance(top, (int, np.integer)) and top >= 1):
        raise ParameterError(f"top must be a positive whole number, got {top!r}")
    if not np.isfinite(threshold_deg) or threshold_deg < 0:
        raise ParameterError(f"the threshold must be an angle >= 0 degrees, got {threshold_deg!r}")
    if mirrored and twins is None:
        raise ParameterError("a mirrored search needs the mirror permutation (twins)")
    threshold = float(distance_from_angle(threshold_deg, metric))
    na = qa.shape[0]
    sides = 2 if mirrored else 1
    found = [[] for _ in range(sides)]  # per side: (rows, cols, values) per band
    starts = list(range(w, max(w, na - w), band))
    for done, r0 in enumerate(starts, start=1):
        r1 = min(na - w, r0 + band)
        # rows r0 − 1 .. r1 of W (one extra for the neighbour test) need D rows
        # r0 − 1 − w .. r1 + w
        lo, hi = max(0, r0 - 1 - w), min(na, r1 + 1 + w)
        for s, z in enumerate(_band_similarities(qa[lo:hi], qb, twins, mirrored, metric, weights)):
            win = np.empty_like(z)
            _diagonal_box_mean(z, w, 1.0, -1.0, win)  # mean of D = 1 − mean of Z
            mask = np.empty(win.shape, dtype=np.uint8)
            _minimum_mask(win, threshold, r0 - lo, r1 - lo, lo,
                          int(exclude_within) if s == 0 else 0, mask)
            rows, cols = np.nonzero(mask)
            found[s].append((rows + lo, cols, win[rows, cols]))
        if progress:
            progress(done, len(starts), "splice points")
    parts = []
    for s in range(sides):
        rows = np.concatenate([f[0] for f in found[s]]) if found[s] else np.zeros(0, np.int64)
        cols = np.concatenate([f[1] for f in found[s]]) if found[s] else np.zeros(0, np.int64)
        vals = np.concatenate([f[2] for f in found[s]]) if found[s] else np.zeros(0)
        keep = separated(rows, cols, vals, min_separation, top)
        parts.append((rows[keep], cols[keep], vals[keep], np.full(keep.size, s == 1)))
    return _merged(parts, metric, top)


def _band_similarities(qa_band, qb, twins, mirrored, metric, weights):
    """Z (and Z*) of a band of A's rows against all of B, float64."""
    if mirrored:
        return bilateral_spectra(qa_band, qb, twins=twins, metric=metric, weights=weights)
    return (similarity(qa_band, qb, metric=metric, weights=weights),)


def _merged(parts, metric, top) -> SplicePoints:
    rows = np.concatenate([p[0] for p in parts]).astype(np.int64)
    cols = np.concatenate([p[1] for p in parts]).astype(np.int64)
    vals = np.concatenate([p[2] for p in parts])
    mirrored = np.concatenate([p[3] for p in parts]).astype(bool)
    order = np.lexsort((cols, rows, mirrored, vals))[:top]
    return SplicePoints(rows[order], cols[order], mirrored[order],
                        equivalent_angle(vals[order], metric))


def _check_half_window(half_window) -> int:
    if not (isinstance(half_window, (int, np.integer)) and half_window >= 0):
        raise ParameterError(f"the half window must be a whole number of frames >= 0, "
                             f"got {half_window!r}")
    return int(half_window)


# ---- clips ------------------------------------------------------------------------

@dataclass(frozen=True)
class Transition:
    """One splice point between named clips, frames 0-based."""

    from_clip: str
    from_frame: int
    to_clip: str
    to_frame: int
    mirrored: bool
    distance_deg: float

    def to_dict(self) -> dict:
        return asdict(self)


def frames_of(seconds: float, fps: float, what: str) -> int:
    """A duration in whole frames (rounded), refusing negative or non-finite ones."""
    if not (np.isfinite(seconds) and seconds >= 0):
        raise ParameterError(f"{what} must be a duration >= 0 seconds, got {seconds!r}")
    return int(round(seconds * fps))


def same_skeleton(clip_a, clip_b) -> bool:
    """The same joints with the same channels (then their states compare as rotations)."""
    a, b = clip_a.skeleton, clip_b.skeleton
    return a.names == b.names and a.channels == b.channels


def check_same_rate(clip_a, clip_b) -> None:
    if clip_a.fps != clip_b.fps:
        raise ParameterError(f"clips {clip_a.name!r} ({clip_a.fps:g} fps) and {clip_b.name!r} "
                             f"({clip_b.fps:g} fps) run at different frame rates; splice "
                             "points need one rate (give --fps, or resample)", clip=clip_b.name)


def check_compatible(clip_a, clip_b) -> None:
    """Two clips can be joined into one motion: the same bones with the same
    channels, one frame rate (splice points alone only need the rate)."""
    bones_a, bones_b = set(clip_a.skeleton.names), set(clip_b.skeleton.names)
    if bones_a != bones_b:
        only_a = ", ".join(sorted(bones_a - bones_b)) or "-"
        only_b = ", ".join(sorted(bones_b - bones_a)) or "-"
        raise SkeletonError(f"clips {clip_a.name!r} and {clip_b.name!r} have different "
                            f"skeletons: bones only in the first: {only_a}; only in the "
                            f"second: {only_b}", clip=clip_b.name)
    dofs_a = {n: clip_a.skeleton.dof_of(n) for n in bones_a}
    other = sorted(n for n in bones_a if clip_b.skeleton.dof_of(n) != dofs_a[n])
    if other:
        raise SkeletonError(f"clips {clip_a.name!r} and {clip_b.name!r} have other channels "
                            f"for bones {', '.join(other)}", clip=clip_b.name)
    if clip_a.fps != clip_b.fps:
        raise ParameterError(f"clips {clip_a.name!r} ({clip_a.fps:g} fps) and {clip_b.name!r} "
                             f"({clip_b.fps:g} fps) run at different frame rates; splice "
                             "points need one rate (give --fps, or resample)", clip=clip_b.name)


def same_clip(clip_a, clip_b) -> bool:
    """One take against itself (then i → i is no transition)."""
    return clip_a is clip_b or (clip_a.name == clip_b.name and clip_a.source == clip_b.source
                                and clip_a.frames == clip_b.frames)


def clip_splice_points(clip_a, clip_b, *, mirrored: bool = False,
                       window_s: float = DEFAULT_WINDOW_S,
                       threshold_deg: float = DEFAULT_THRESHOLD_DEG,
                       min_separation_s: float = DEFAULT_MIN_SEPARATION_S,
                       min_jump_s: float = DEFAULT_MIN_JUMP_S, top: int | None = None,
                       joints="paper", metric: str = "paper", footing: bool | None = None,
                       progress=None) -> list[Transition]:
    """Transitions from ``clip_a`` into ``clip_b`` (and its mirror image with
    ``mirrored``), lowest distance first, at most ``top``.

    ``window_s``: the whole matching window (2w + 1 frames); ``threshold_deg``:
    the largest windowed distance kept; ``min_separation_s``: minima closer than
    this in both clips count as one; ``min_jump_s``: for a clip against itself,
    the smallest jump |j − i| (the mirrored search has no such limit: i → i* is a
    real change of side). States are the ``joints`` set, heading-free; clips of
    two rigs compare on the common footing of :mod:`bmsdb.poses` instead, and so
    do any two with ``footing`` (a clip retargeted from another rig: its joints
    carry that rig's movement, not this one's rest posture).
    """
    check_same_rate(clip_a, clip_b)
    fps = clip_a.fps
    half = frames_of(window_s, fps, "the window") // 2
    if same_skeleton(clip_a, clip_b) and not footing:
        qa, names = clip_a.states(joints, "heading-free")
        qb, _ = clip_b.states(joints, "heading-free")
        twins = mirror_permutation(clip_a.skeleton, names) if mirrored else None
    else:  # two rigs: compare where their segments point (bmsdb.poses)
        from .poses import SLOT_TWINS, direction_states
        qa, qb = direction_states(clip_a), direction_states(clip_b)
        twins = SLOT_TWINS if mirrored else None
    exclude = frames_of(min_jump_s, fps, "the smallest jump") if same_clip(clip_a, clip_b) else 0
    found = find_splice_points(
        qa, qb, half_window=half, threshold_deg=threshold_deg, twins=twins, mirrored=mirrored,
        min_separation=max(1, frames_of(min_separation_s, fps, "the separation")),
        exclude_within=exclude, top=top, metric=metric, progress=progress)
    return [Transition(clip_a.name, int(i), clip_b.name, int(j), bool(m), float(d))
            for i, j, m, d in zip(found.from_frames, found.to_frames, found.mirrored,
                                  found.distance_deg)]
