"""Segmentation: where in a take the activity changes.

Pure array code over a clip's Z as equivalent angles (degrees, N×N, at ``fps``).
The self-similarity 1 − θ/90° is block-averaged to about ``SEGMENT_FPS``. An
exercise, a gait, a dance step is rhythmic: two stretches of the same activity
hold the same poses but in another phase, so pose against pose they look unlike
(the checkerboard inside a bout). Each pose is therefore compared with its best
match within ``cycle_s`` of the other (a sliding maximum over one axis, made
symmetric), which makes a bout of one activity a uniform block whatever its
phase. Foote's novelty (a Gaussian-tapered checkerboard kernel slid along the
identity axis) is computed on that at several kernel widths, since a change
between two long bouts and one between short bouts show at different scales;
each curve is normalised by its own robust spread and the curves are averaged.
Near the ends of the take the kernel is cut to the part inside it and
renormalised, so a boundary a second from an end is found like any other. A
boundary is a peak that is the highest within ``min_gap_s`` and stands out from
the curve's *local* statistics (median and spread over ``context_s`` around it)
by ``threshold`` — not against the take's maximum, which one strong change (or
an edge) would set for all — and whose two sides differ by at least
``min_contrast_deg`` (the mean over the kernel widths of the within-minus-across
similarity, × 90°): the spreads are relative, and on a take of one activity
(a plain walk) some peak always stands out from them.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ParameterError

SEGMENT_FPS = 10.0   # phrases last seconds: their boundaries need no finer time


@dataclass(frozen=True)
class SegmentParams:
    """Kernel widths (full width, seconds), the least gap between boundaries, the
    window of local statistics and how far (in local spreads) a peak must stand out;
    the window a pose's best match is sought in (a movement cycle: a stride, a
    jumping jack, one knee raise last about 1–1.5 s) and the least contrast, in
    degrees of mean equivalent angle, between the two sides of a boundary."""

    kernels_s: tuple[float, ...] = (3.0, 6.0, 12.0)
    min_gap_s: float = 3.0
    context_s: float = 20.0
    threshold: float = 1.0
    edge_s: float = 1.0          # no boundary closer than this to an end
    cycle_s: float = 1.5
    min_contrast_deg: float = 8.0

    def __post_init__(self):
        values = (*self.kernels_s, self.min_gap_s, self.context_s, self.threshold, self.edge_s,
                  self.cycle_s, self.min_contrast_deg)
        if not self.kernels_s or not all(np.isfinite(v) and v > 0 for v in values):
            raise ParameterError(f"segmentation parameters must be positive: {self}")


def block_similarity(z_deg: np.ndarray, fps: float) -> tuple[np.ndarray, int]:
    """1 − θ/90° block-averaged to about SEGMENT_FPS: (N, N) -> ((m, m), step)."""
    n = z_deg.shape[0]
    step = max(1, int(round(fps / SEGMENT_FPS)))
    m = -(-n // step)
    sim = 1.0 - np.clip(np.asarray(z_deg, dtype=np.float64), 0, 90) / 90.0
    if step > 1:
        pad = m * step - n
        sim = np.pad(sim, ((0, pad), (0, pad)), mode="edge")
        sim = sim.reshape(m, step, m, step).mean(axis=(1, 3))
    return sim, step


def phase_free_similarity(sim: np.ndarray, reach: int) -> np.ndarray:
    """Each cell the best similarity of row i's pose to the poses within ``reach``
    blocks of column j, averaged with its transpose: (m, m) -> (m, m), symmetric.
    Where the window passes an edge it holds only the cells inside."""
    if reach < 1:
        return sim
    m = sim.shape[0]
    padded = np.full((m, m + 2 * reach), -np.inf)
    padded[:, reach:reach + m] = sim
    best = np.lib.stride_tricks.sliding_window_view(padded, 2 * reach + 1, axis=1).max(axis=2)
    return (best + best.T) / 2


def checkerboard(half: int) -> np.ndarray:
    """Foote's kernel, (2·half)², Gaussian taper, + on the two diagonal blocks."""
    x = np.arange(-half, half) + 0.5
    taper = np.exp(-0.5 * (x / (0.5 * half)) ** 2)
    return np.outer(np.sign(x), np.sign(x)) * np.outer(taper, taper)


def foote_novelty(sim: np.ndarray, half: int) -> np.ndarray:
    """Novelty at every block of a similarity matrix (m, m) -> (m,): the weighted
    mean similarity within the two bouts minus that across them, the kernel cut
    at the matrix's edges (each side keeps its weight: the means are over the
    cells inside), or 0 where that is below 0 or a side has no cell."""
    from ._novelty_kernel import foote_novelty as compiled
    return compiled(np.ascontiguousarray(sim, dtype=np.float64), checkerboard(half))


def novelty_curves(z_deg: np.ndarray, fps: float, params: SegmentParams | None = None
                   ) -> tuple[np.ndarray, int]:
    """Novelty at each kernel width on the phase-free similarity, at the block rate
    (mean similarity within the two sides minus across them): (N, N) -> ((K, m), step)."""
    p = params or SegmentParams()
    sim, step = block_similarity(z_deg, fps)
    rate = fps / step
    sim = phase_free_similarity(sim, int(round(p.cycle_s * rate / 2)))
    curves = [foote_novelty(sim, max(2, int(round(width * rate / 2)))) for width in p.kernels_s]
    return np.asarray(curves), step


def normalised(curves: np.ndarray) -> np.ndarray:
    """Each curve (K, m) divided by its own robust spread (median absolute deviation)."""
    centre = np.median(curves, axis=1, keepdims=True)
    return curves / (np.median(np.abs(curves - centre), axis=1, keepdims=True) + 1e-9)


def pick_boundaries(curve: np.ndarray, rate: float, params: SegmentParams | None = None,
                    contrast: np.ndarray | None = None) -> list[int]:
    """Peaks of a novelty curve (m,) at ``rate``: highest within the gap, over the
    local median by ``threshold`` local spreads, not within ``edge_s`` of an end,
    and, if ``contrast`` (m,) is given (similarity within minus across), with at
    least ``min_contrast_deg`` / 90° of it."""
    p = params or SegmentParams()
    m = curve.size
    gap = max(1, int(round(p.min_gap_s * rate)))
    context = max(gap, int(round(p.context_s * rate / 2)))
    edge = int(round(p.edge_s * rate))
    found = []
    for t in range(edge, m - edge):
        lo, hi = max(0, t - gap), min(m, t + gap + 1)
        if curve[t] < curve[lo:hi].max() or (curve[lo:t] == curve[t]).any():
            continue        # not the highest near it (the first of equals)
        local = curve[max(0, t - context):t + context + 1]
        centre = np.median(local)
        spread = np.median(np.abs(local - centre)) + 1e-9
        if curve[t] > centre + p.threshold * spread and curve[t] > 0 and (
                contrast is None or contrast[t] * 90.0 >= p.min_contrast_deg):
            found.append(t)
    return found


def segment(z_deg: np.ndarray, fps: float, params: SegmentParams | None = None
            ) -> list[tuple[int, int]]:
    """Phrases of a take: (N, N) Z angles at ``fps`` -> [(start, end)] covering 0..N,
    frames at that rate."""
    z_deg = np.asarray(z_deg)
    if z_deg.ndim != 2 or z_deg.shape[0] != z_deg.shape[1]:
        raise ParameterError(f"z_deg must be a square matrix, got shape {z_deg.shape}")
    n = z_deg.shape[0]
    if n < 4:
        return [(0, n)] if n else []
    p = params or SegmentParams()
    curves, step = novelty_curves(z_deg, fps, p)
    rate = fps / step
    peaks = pick_boundaries(normalised(curves).mean(axis=0), rate, p, contrast=curves.mean(axis=0))
    cuts = [min(n - 1, t * step + step // 2) for t in peaks]
    bounds = [0] + cuts + [n]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
