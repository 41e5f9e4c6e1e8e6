"""The bilateral spectrum as a clip file stores it: states in, compact arrays out,
and back to the values each reader needs. Pure array code (the HDF5 side is
:mod:`bmsdb.store.hdf5`).

Two levels, both of the paper metric on the paper joints, heading-free root, at
the motif analysis rate (``MotifParams().analysis_fps``, 30 fps; the analysis
frames are :func:`bmsdb.motifs.analysis_frames`, M of them):

* the **band**: ``band[i, k]`` is the equivalent angle θ = 2·arccos(1 − D) of
  ``Z[i, i + k]`` (and of ``Z*[i, i + k]``), k = 0..W−1, W = min(M, lag bound).
  Z and Z* are symmetric (the mirror is an isometry and an involution, and twins
  weigh alike), so the band holds every pair at a lag under the bound: M × W
  values each, linear in the clip's length.
* the **coarse level**: per block of ``block`` clip frames, the mean of Z and of
  Z* over the analysis frames in each pair of blocks (stored as the angle of that
  mean) and the least angle in it (so a stripe one frame wide survives): at most
  1024 × 1024, and no more than about ``coarse_cells_per_frame`` · M cells, so it
  too stays in proportion to the clip; its step is 0.1° (error at most 0.05°, under
  half a brightness level of a picture with θ_max = 30°).

Why these bounds (:func:`spectra_params`): motif analysis cuts a take into windows
of ``MAX_ANALYSIS_FRAMES`` (1800) analysis frames and looks at every pair inside
a window, so the lag bound is that window: every value analysis reads is stored.
Past ``exact_lags`` (13.5 s: the widest novelty kernel's 12 s with the 1.5 s
within which segmentation seeks a pose's best match, the anti-phase window's 3 s
and the descriptor lags' 2 s all average inside it) analysis only compares values
with its thresholds after a 3-frame smoothing, so there a value above the
ceiling (3 × the largest such threshold, 12°: 36°) is stored as the ceiling —
no comparison can tell — and the band compresses to a fraction.

Values are codes ``round(θ / step)`` in uint16, step 0.01° (error at most 0.005°;
at 0.05° ties between neighbouring values moved or swapped weak state
repetitions); ``NO_PAIR`` (65535) fills the band past the clip's end.
``SpectraParams.far_step_deg`` can give the lags from ``exact_lags`` on a coarser
step (codes still in 0.01° units, multiples of it); it is off by default: at
0.1° the band of the 63 s Bandai-Namco dance stores in 12 % less, but a weak
state repetition of CMU 55_27 whose pair lies just past the exact lags was no
longer found from the band (README "Stored spectra").
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import ParameterError
from ..segmentation import SegmentParams
from ..motifs import MAX_ANALYSIS_FRAMES, MotifParams, analysis_frames
from .matrices import bilateral_spectra, spectrum_tiles
from .metrics import distance_from_angle, equivalent_angle

#: Version of the stored layout (the clip-file format that introduced it; 4: its
#: attributes in one JSON header; 5: its arrays coded before gzip and the far lags
#: in ``far_step_deg``, :mod:`bmsdb.store.hdf5`).
LAYOUT_VERSION = 5
#: The code of a band cell past the clip's end.
NO_PAIR = np.iinfo(np.uint16).max
#: Rows of the band computed at once (rows × (rows + W) values of each spectrum).
_BAND_ROWS = 256


@dataclass(frozen=True)
class SpectraParams:
    """What a stored spectrum was made with (all recorded in the file)."""

    metric: str = "paper"
    joints: str = "paper"
    root: str = "heading-free"
    analysis_fps: float = 30.0
    lag_bound: int = MAX_ANALYSIS_FRAMES     # analysis frames
    exact_lags: int = 240                    # analysis frames stored without ceiling
    far_ceiling_deg: float = 36.0
    step_deg: float = 0.01
    #: the step of the lags from ``exact_lags`` on (0: ``step_deg``, as clip format 4
    #: stored them); a multiple of ``step_deg``, the codes stay in ``step_deg``
    far_step_deg: float = 0.0
    coarse_step_deg: float = 0.1             # pictures: a brightness level is 0.12° at 30°
    coarse_cells_per_frame: int = 32
    coarse_max_side: int = 1024

    @property
    def max_error_deg(self) -> float:
        """At the exact lags (under ``exact_lags``)."""
        return self.step_deg / 2

    @property
    def far_factor(self) -> int:
        """Codes per step of the far lags (1 when they have the exact lags' step)."""
        if not self.far_step_deg:
            return 1
        factor = int(round(self.far_step_deg / self.step_deg))
        if factor < 1 or abs(factor * self.step_deg - self.far_step_deg) > 1e-9 * factor:
            raise ParameterError(f"far_step_deg {self.far_step_deg} is not a multiple of "
                                 f"step_deg {self.step_deg}")
        return factor

    @property
    def far_max_error_deg(self) -> float:
        """At the lags from ``exact_lags`` on (below the ceiling)."""
        return self.far_factor * self.step_deg / 2

    def to_dict(self) -> dict:
        return asdict(self)


def spectra_params(motif_params: MotifParams | None = None) -> SpectraParams:
    """The stored spectrum that serves motif analysis with these parameters
    (module docstring): lag bound = its window, exact lags = the longest stretch
    it averages over (plus the novelty block), ceiling = its smoothing width × its
    largest threshold compared at long lags."""
    p = motif_params or MotifParams()
    fps = p.analysis_fps
    # the widest novelty kernel of the segmentation with its best-match window, the
    # longest anti-phase scan
    seg = SegmentParams()
    averaged_s = max(max(seg.kernels_s) + seg.cycle_s, p.anti_phase_max_window_s,
                     p.min_still_s, 2.0)
    exact = int(math.ceil(averaged_s * fps)) + int(math.ceil(fps / 10.0)) + 1
    smoothing = max(1, int(round(p.smooth_s * fps)))
    ceiling = smoothing * max(p.path_deg, p.reflected_path_deg, p.state_deg)
    return SpectraParams(analysis_fps=fps, exact_lags=max(exact, 240),
                         far_ceiling_deg=float(math.ceil(ceiling)))


# ---- the codes -------------------------------------------------------------------
def encode_angles(theta_deg, step_deg: float) -> np.ndarray:
    """Angles in degrees -> uint16 codes round(θ / step). Same shape."""
    top = NO_PAIR - 1
    return np.minimum(np.rint(np.asarray(theta_deg) / step_deg), top).astype(np.uint16)


def encode_far(theta_deg, params: SpectraParams) -> np.ndarray:
    """Angles at the far lags -> codes in ``step_deg`` that are multiples of
    ``far_factor``: round(θ / far_step) · far_factor."""
    factor = params.far_factor
    top = (NO_PAIR - 1) // factor
    steps = np.minimum(np.rint(np.asarray(theta_deg) / (factor * params.step_deg)), top)
    return (steps * factor).astype(np.uint16)


def decode_angles(codes, step_deg: float) -> np.ndarray:
    """uint16 codes -> angles in degrees (float64; NO_PAIR becomes NaN)."""
    codes = np.asarray(codes)
    out = codes.astype(np.float64) * step_deg
    out[codes == NO_PAIR] = np.nan
    return out


@dataclass
class StoredSpectra:
    """A clip's stored spectrum (module docstring).

    ``frames`` (M,) the analysis frames (indices of clip frames); ``band_z``,
    ``band_zs`` (M, W) codes; ``block`` clip frames per coarse cell; ``z_mean``,
    ``zs_mean``, ``z_min``, ``zs_min`` (P, P) codes, P = ceil(clip_frames / block);
    ``fps`` the clip's rate, ``clip_frames`` N; ``joint_names`` of the states.
    """

    frames: np.ndarray
    band_z: np.ndarray
    band_zs: np.ndarray
    block: int
    z_mean: np.ndarray
    zs_mean: np.ndarray
    z_min: np.ndarray
    zs_min: np.ndarray
    fps: float
    clip_frames: int
    joint_names: tuple[str, ...]
    params: SpectraParams = field(default_factory=SpectraParams)

    @property
    def rate(self) -> float:
        """Analysis frames per second (about ``params.analysis_fps``)."""
        m = self.frames.size
        return self.fps if m < 2 else (m - 1) / ((self.clip_frames - 1) / self.fps)

    @property
    def width(self) -> int:
        return int(self.band_z.shape[1])

    def arrays(self) -> dict[str, np.ndarray]:
        return {"frames": self.frames, "band/z": self.band_z, "band/zs": self.band_zs,
                "coarse/z_mean": self.z_mean, "coarse/zs_mean": self.zs_mean,
                "coarse/z_min": self.z_min, "coarse/zs_min": self.zs_min}

    # ---- for motif analysis -------------------------------------------------------
    def window(self, w0: int, w1: int) -> tuple[np.ndarray, np.ndarray]:
        """Z and Z* of analysis frames [w0, w1) as angle matrices in degrees, as
        :func:`bmsdb.motifs.detect_motifs` takes them: two (n, n) float64."""
        n = w1 - w0
        if not (0 <= w0 < w1 <= self.frames.size) or n > self.width:
            raise ParameterError(f"analysis frames [{w0}, {w1}) are not within the stored band "
                                 f"({self.frames.size} frames, lags under {self.width})")
        i, j = np.triu_indices(n)
        out = []
        for band in (self.band_z, self.band_zs):
            m = np.empty((n, n))
            m[i, j] = band[w0 + i, j - i]
            m[j, i] = m[i, j]
            out.append(m * self.params.step_deg)
        return out[0], out[1]

    def check_serves(self, idx, *, metric: str, joints, root: str,
                     params: MotifParams) -> None:
        """ParameterError unless this band is what analysis with these settings
        would compute: same frames, metric, joints, root, and bounds that cover
        its window, averages and thresholds."""
        need = spectra_params(params)
        made = self.params
        if (metric, joints, root) != (made.metric, made.joints, made.root):
            raise ParameterError(f"the stored spectrum is of {made.metric} metric, {made.joints} "
                                 f"joints, root {made.root}; not {metric}, {joints}, {root}")
        if not np.array_equal(np.asarray(idx), self.frames):
            raise ParameterError("the stored spectrum is of other analysis frames")
        if (min(made.lag_bound, self.frames.size) < min(MAX_ANALYSIS_FRAMES, self.frames.size)
                or made.exact_lags < need.exact_lags
                or made.far_ceiling_deg < need.far_ceiling_deg):
            raise ParameterError("the stored spectrum's bounds do not cover these motif parameters")

    # ---- for pictures -----------------------------------------------------------
    def coarse_spectra(self) -> tuple[np.ndarray, np.ndarray]:
        """Block means of Z and Z* as spectrum values (1 − D): two (P, P) float64."""
        return tuple(1.0 - distance_from_angle(decode_angles(c, self.params.coarse_step_deg),
                                               self.params.metric)
                     for c in (self.z_mean, self.zs_mean))

    def coarse_minima_deg(self) -> tuple[np.ndarray, np.ndarray]:
        """The least angle of Z and of Z* in each block, degrees: two (P, P)."""
        return tuple(decode_angles(c, self.params.coarse_step_deg)
                     for c in (self.z_min, self.zs_min))

    def band_angles(self) -> tuple[np.ndarray, np.ndarray]:
        """The band as angles in degrees (NaN past the end): two (M, W) float64."""
        return (decode_angles(self.band_z, self.params.step_deg),
                decode_angles(self.band_zs, self.params.step_deg))


# ---- computing it ------------------------------------------------------------------
def band_codes(q, twins, width: int, params: SpectraParams) -> tuple[np.ndarray, np.ndarray]:
    """The band of Z and Z* of states q (M, J, 4) at lags 0..width−1, as codes:
    two (M, width) uint16 (module docstring). Rows in blocks: memory
    O(rows · (rows + width)), time O(M · width · J)."""
    m = q.shape[0]
    out = [np.full((m, width), NO_PAIR, np.uint16) for _ in range(2)]
    lags = np.arange(width)[None, :]
    for r0 in range(0, m, _BAND_ROWS):
        r1 = min(m, r0 + _BAND_ROWS)
        c1 = min(m, r1 + width - 1)
        pair = bilateral_spectra(q[r0:r1], q[r0:c1], twins=twins, metric=params.metric,
                                 dtype=np.float64)
        cols = np.arange(r1 - r0)[:, None] + lags          # column of (row, lag) in the block
        inside = cols < c1 - r0
        cols = np.minimum(cols, c1 - r0 - 1)
        rows = np.arange(r1 - r0)[:, None]
        for spectrum, codes in zip(pair, out):
            theta = equivalent_angle(1.0 - spectrum[rows, cols], params.metric)
            far = theta[:, params.exact_lags:]
            np.minimum(far, params.far_ceiling_deg, out=far)
            block = encode_angles(theta, params.step_deg)
            if params.far_factor > 1:
                block[:, params.exact_lags:] = encode_far(far, params)
            block[~inside] = NO_PAIR
            codes[r0:r1] = block
    return out[0], out[1]


def coarse_block(clip_frames: int, frames: np.ndarray, params: SpectraParams) -> int:
    """Clip frames per coarse cell: the side at most ``coarse_max_side`` and
    about √(cells_per_frame · M), and every block holding an analysis frame."""
    m = frames.size
    side = min(params.coarse_max_side, max(1, math.ceil(math.sqrt(params.coarse_cells_per_frame * m))))
    gap = int(np.diff(frames).max()) if m > 1 else 1
    return max(1, -(-clip_frames // side), gap)


def coarse_codes(q, twins, groups: np.ndarray, params: SpectraParams, tile: int = 1024):
    """Means and least angles of Z and Z* over groups of frames, tile by tile.

    q (M, J, 4); groups (M,) non-decreasing block of each frame, every block
    0..P−1 present -> four (P, P) uint16 codes: z_mean, zs_mean, z_min, zs_min.
    Memory: four P² float64 plus one pair of tiles."""
    counts = np.bincount(groups).astype(np.float64)
    p = counts.size
    sums = [np.zeros((p, p)) for _ in range(2)]
    highs = [np.full((p, p), -np.inf) for _ in range(2)]
    for t in spectrum_tiles(q, twins=twins, metric=params.metric, tile=tile, dtype=np.float64):
        rg, cg = groups[t.rows], groups[t.cols]
        r_starts = np.flatnonzero(np.r_[True, rg[1:] != rg[:-1]])
        c_starts = np.flatnonzero(np.r_[True, cg[1:] != cg[:-1]])
        rb, cb = rg[r_starts], cg[c_starts]
        for values, total, high in zip((t.Z, t.Zs), sums, highs):
            part = np.add.reduceat(np.add.reduceat(values, r_starts, axis=0), c_starts, axis=1)
            total[np.ix_(rb, cb)] += part
            top = np.maximum.reduceat(np.maximum.reduceat(values, r_starts, axis=0),
                                      c_starts, axis=1)
            high[np.ix_(rb, cb)] = np.maximum(high[np.ix_(rb, cb)], top)
    # Z and Z* are symmetric, their block sums and maxima too but for the order of
    # the sums: made exactly so, the coarse level is stored as its upper triangle
    sums = [0.5 * (s + s.T) for s in sums]
    highs = [np.maximum(h, h.T) for h in highs]
    pairs = counts[:, None] * counts[None, :]
    step = params.coarse_step_deg
    means = [encode_angles(equivalent_angle(1.0 - s / pairs, params.metric), step) for s in sums]
    minima = [encode_angles(equivalent_angle(1.0 - h, params.metric), step) for h in highs]
    return means[0], means[1], minima[0], minima[1]


def stored_spectra(q, twins, fps: float, joint_names=(), params: SpectraParams | None = None
                   ) -> StoredSpectra:
    """The stored spectrum of a clip's states: q (N, J, 4) at the clip's rate
    ``fps`` (paper joints, heading-free root, as ``params`` says), twins (J,)
    the mirror permutation -> StoredSpectra."""
    params = params or spectra_params()
    q = np.asarray(q, dtype=np.float64)
    n = q.shape[0]
    frames = analysis_frames(n, fps, params.analysis_fps).astype(np.int32)
    qa = np.ascontiguousarray(q[frames])
    width = max(1, min(params.lag_bound, frames.size))
    band_z, band_zs = band_codes(qa, twins, width, params)
    block = coarse_block(n, frames, params)
    z_mean, zs_mean, z_min, zs_min = coarse_codes(qa, twins, frames // block, params)
    return StoredSpectra(frames, band_z, band_zs, block, z_mean, zs_mean, z_min, zs_min,
                         float(fps), int(n), tuple(joint_names), params)


def clip_stored_spectra(clip, params: SpectraParams | None = None) -> StoredSpectra:
    """:func:`stored_spectra` of a clip (its states and mirror permutation)."""
    from .clips import clip_states
    params = params or spectra_params()
    s = clip_states(clip, joints=params.joints, root=params.root)
    return stored_spectra(s.a, s.twins, clip.fps, s.names, params)


def spectra_difference_deg(a: StoredSpectra, b: StoredSpectra) -> float:
    """The largest difference in degrees between two stored spectra of one clip
    (inf when their shapes or frames differ): a check of a stored one against a
    recomputation, which may differ by a code where a value sits on a rounding edge."""
    if a.block != b.block or not np.array_equal(a.frames, b.frames):
        return math.inf
    worst = 0.0
    for name, x in a.arrays().items():
        y = b.arrays()[name]
        if x.shape != y.shape:
            return math.inf
        if name == "frames":
            continue
        if not np.array_equal(x == NO_PAIR, y == NO_PAIR):
            return math.inf
        step = a.params.step_deg if name.startswith("band") else a.params.coarse_step_deg
        d = np.abs(x.astype(np.int64) - y.astype(np.int64))[x != NO_PAIR]
        worst = max(worst, float(d.max(initial=0)) * step)
    return worst
