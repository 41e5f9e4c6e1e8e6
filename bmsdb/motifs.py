"""Motifs: the paper's spectral motifs in a clip (segments: :mod:`bmsdb.segmentation`).

Everything here is pure array code over a clip's spectra, given as equivalent
angles in degrees (θ = 2·arccos(Z), 0° = identical): ``z_deg`` (N×N, Z) and
``zs_deg`` (N×N, Z*), sampled at ``fps``, plus the rapidity in degrees per
second. :func:`detect_motifs` returns :class:`Finding` lists; frames are 0-based
at the rate of the arrays given, ``end`` exclusive.

The vocabulary (DESIGN.md §4) and how each is found:

``stillness``
    every pose within ``still_deg`` of every other for at least ``min_still_s``
    (the identity band of Z is wide); the rapidity (paper eq. 17) is reported
    beside it.
``path_repetition``
    a run along an off-diagonal of Z (lag ≥ ``min_lag_s``) whose smoothed angle
    stays under ``path_deg`` for ``min_path_s``; partner = the run shifted by the
    lag, period = the lag.
``palindromic_repetition`` / ``palindromic_anti_phase``
    the same along an anti-diagonal of Z / of Z*, starting within
    ``palindrome_reach_s`` of the identity axis region it mirrors; partner = the
    reversed stretch on the other side.
``symmetric``
    the diagonal of Z* under ``symmetric_deg`` for ``min_symmetric_s`` while the
    body moves (a held symmetric pose is stillness, not symmetric motion).
``state_repetition`` / ``reflected_state_repetition``
    an isolated minimum of Z / Z* under ``state_deg`` at least ``min_state_gap_s``
    off the axis, on no path or palindrome; for the reflected kind both moments
    must be asymmetric (Z*ᵢᵢ and Z*ⱼⱼ over ``symmetric_deg``).
``reflected_path_repetition``
    a run along an off-diagonal of Z* under ``reflected_path_deg``.
``anti_phase``
    windows of ``anti_phase_window_s`` up to ``anti_phase_max_window_s`` whose Z
    lag profile has a cycle T (under ``anti_phase_cycle_deg``) and whose Z* lag
    profile has its minimum at 0.4–0.6 T below the window's own Z* diagonal
    (asymmetric states repeated on the other side), either clean (gait: under
    ``anti_phase_band_deg`` with Z at T under ``path_deg``) or natural (knee
    raises, twists, one-hand toe touches: under ``anti_phase_natural_band_deg``
    and ``anti_phase_contrast_deg`` under Z there); period = T.

Where one motif explains another, only the explanation is reported: reflected
paths at half-integer multiples of an anti-phase cycle, path repetitions at the
cycle of a natural anti-phase, Z* paths that are also Z
paths (symmetric motion makes Z* copy Z), and palindromes centred inside
periodic motion (an oscillation is time-symmetric about each turning point).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np

from .errors import ParameterError
from .segmentation import segment

@dataclass(frozen=True)
class MotifKind:
    """One motif of the vocabulary: what the pictures, the web page and the CLI
    help show, and where it sits in a descriptor."""

    name: str
    colour: str                 # "#rrggbb", legible on red, cyan, black and white
    help: str                   # its signature in the spectrum, one line
    descriptor_slots: tuple[int, int]   # (coverage, best score) in :func:`descriptor`


def _kinds(*rows) -> tuple[MotifKind, ...]:
    return tuple(MotifKind(name, colour, text, (2 * k, 2 * k + 1))
                 for k, (name, colour, text) in enumerate(rows))


#: The one table of motifs (DESIGN.md §4); MOTIFS is its names, in this order.
MOTIF_TABLE: tuple[MotifKind, ...] = _kinds(
    ("stillness", "#ffc800", "a held pose: a wide bright band along the identity axis of Z"),
    ("state_repetition", "#ff7800", "a pose met again: an off-diagonal bright spot in Z"),
    ("path_repetition", "#b8860b", "a phrase repeated: an off-diagonal stripe of Z parallel to the axis"),
    ("palindromic_repetition", "#b400ff",
     "a phrase then the same backwards: a stripe of Z perpendicular to the axis"),
    ("symmetric", "#00c800", "each moment its own mirror image: Z* near 1 along the axis (jumping jacks)"),
    ("reflected_state_repetition", "#0078ff",
     "a pose met again mirrored: an off-axis spot in Z* while Z*'s diagonal stays low"),
    ("reflected_path_repetition", "#003cc8",
     "a phrase repeated on the other side: an off-diagonal stripe of Z*"),
    ("anti_phase", "#ff00a0",
     "left and right alternate (gait): a Z* stripe at half the cycle, low Z* diagonal"),
    ("palindromic_anti_phase", "#78ff78",
     "a phrase then its mirror backwards: a Z* stripe perpendicular to the axis"),
)
MOTIFS = tuple(k.name for k in MOTIF_TABLE)
MOTIF_KINDS = {k.name: k for k in MOTIF_TABLE}


@dataclass(frozen=True)
class MotifParams:
    """Thresholds, in degrees (equivalent angle) and seconds."""

    analysis_fps: float = 30.0        # spectra are computed at about this rate
    still_deg: float = 5.0
    min_still_s: float = 0.5
    path_deg: float = 10.0
    reflected_path_deg: float = 12.0
    anti_phase_band_deg: float = 16.0
    min_path_s: float = 0.75
    min_lag_s: float = 0.4
    smooth_s: float = 0.1
    palindrome_reach_s: float = 0.25
    state_deg: float = 6.0
    min_state_gap_s: float = 0.5
    state_halfwidth_s: float = 0.1
    symmetric_deg: float = 15.0
    min_symmetric_s: float = 1.0
    anti_phase_window_s: float = 3.0
    anti_phase_margin_deg: float = 4.0
    # natural alternating exercises (set on the labelled takes of issue 18, CMU
    # 13_29-13_31): knee raises, twists and one-hand toe touches cycle in 2.5-4 s,
    # their Z* band at T/2 lies at 14-22° (not a copy's <12°) but 7-29° under
    # Z there; symmetric exercises have Z* over Z at T/2 (contrast < 0)
    anti_phase_max_window_s: float = 9.0    # longest scan window (cycles up to 6 s)
    anti_phase_cycle_deg: float = 16.0      # Z at the cycle T: a natural repeat, not a copy
    anti_phase_contrast_deg: float = 6.0    # Z − Z* at T/2 that makes a band without a clean one
    anti_phase_natural_band_deg: float = 22.0   # ... and the most Z* may be there (copies of an
    # asymmetric phrase, P + P, show 25-49° at T/2 by chance)

    def __post_init__(self):
        for name, value in asdict(self).items():
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"motif parameter {name} must be positive, got {value!r}")


@dataclass
class Finding:
    """One motif occurrence. Frames are 0-based, ``end`` exclusive; ``partner_*``
    is the repeat, mirror or reversal it pairs with; ``period`` in frames."""

    motif: str
    start: int
    end: int
    score: float
    partner_start: int | None = None
    partner_end: int | None = None
    period: float | None = None
    extra: dict = field(default_factory=dict, repr=False)

    @property
    def extent(self) -> tuple[int, int]:
        """The stretch the finding covers, partner included."""
        lo, hi = self.start, self.end
        if self.partner_start is not None:
            lo, hi = min(lo, self.partner_start), max(hi, self.partner_end)
        return lo, hi

    def to_dict(self) -> dict:
        return {"motif": self.motif, "start": int(self.start), "end": int(self.end),
                "score": round(float(self.score), 4),
                "partner_start": None if self.partner_start is None else int(self.partner_start),
                "partner_end": None if self.partner_end is None else int(self.partner_end),
                "period": None if self.period is None else round(float(self.period), 3)}


# ---- small array helpers ------------------------------------------------------
def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average (edges use the part of the window that exists)."""
    if width <= 1 or x.size == 0:
        return x.astype(np.float64)
    kernel = np.ones(width)
    # numpy's mode="same" is as long as the longer input: slice the full
    # convolution instead, so a clip shorter than the window keeps its length
    start = (width - 1) // 2
    num = np.convolve(x, kernel)[start:start + x.size]
    den = np.convolve(np.ones(x.size), kernel)[start:start + x.size]
    return num / den


def _smoothed_runs(x: np.ndarray, width: int, limit: float) -> list[tuple[int, int]]:
    """``_runs(_smooth(x, width) < limit)``; compiled for the width of every
    default (3 analysis frames), where a Python call a diagonal was most of the
    path and palindrome detectors' time."""
    if width != 3 or x.size == 0:
        return _runs(_smooth(x, width) < limit)
    from ._motif_kernel import smoothed_runs
    return [(int(a), int(b)) for a, b in smoothed_runs(np.asarray(x, np.float64), float(limit))]


def _run_rows(table: np.ndarray, means: np.ndarray) -> list[tuple[int, int, int, float]]:
    """The compiled walk's (R, 3) table and (R,) means as the detectors' rows."""
    return [(int(x), int(a), int(b), float(mean))
            for (x, a, b), mean in zip(table.tolist(), means.tolist())]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of each run of True."""
    if mask.size == 0:
        return []
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def frames_in(seconds: float, fps: float) -> int:
    return max(1, int(round(seconds * fps)))


def limit_score(mean_deg: float, limit_deg: float) -> float:
    return float(np.clip(1.0 - mean_deg / limit_deg, 0.0, 1.0))


def iou(a: tuple[int, int], b: tuple[int, int]) -> float:
    inter = max(0, min(a[1], b[1]) - max(a[0], b[0]))
    union = max(a[1], b[1]) - min(a[0], b[0])
    return inter / union if union > 0 else 0.0


def _check_square(name: str, m: np.ndarray) -> None:
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise ParameterError(f"{name} must be a square matrix, got shape {m.shape}")


# ---- the detectors -------------------------------------------------------------
def stillness(z_deg: np.ndarray, fps: float, p: MotifParams) -> list[Finding]:
    """Stretches where the body stays put: every pose within ``still_deg`` of every
    other over ``min_still_s`` (a wide bright band along the identity axis of Z;
    mocap jitter makes raw rapidity a poor judge of this). (N, N) -> findings."""
    n = z_deg.shape[0]
    half = max(1, frames_in(p.min_still_s, fps) // 2)
    radius = np.full(n, np.inf)
    for t in range(half, n - half):
        radius[t] = z_deg[t, t - half:t + half + 1].max()
    out = []
    grown: list[list[int]] = []
    for a, b in _runs(radius < p.still_deg):
        a, b = max(0, a - half), min(n, b + half)   # a still frame stands for its window
        if grown and a <= grown[-1][1]:
            grown[-1][1] = b
        else:
            grown.append([a, b])
    for a, b in grown:
        if b - a >= frames_in(p.min_still_s, fps):
            inner = radius[a:b][np.isfinite(radius[a:b])]
            out.append(Finding("stillness", a, b, limit_score(float(inner.mean()), p.still_deg)))
    return out


def diagonal_runs(angle: np.ndarray, limit_deg: float, min_len: int, min_lag: int,
                  smooth: int) -> list[tuple[int, int, int, float]]:
    """Runs along off-diagonals of an angle matrix under ``limit_deg``.

    angle: (N, N). Returns (lag, start, end, mean angle): frames i in [start, end)
    with angle[i, i + lag] low, best lag kept where neighbouring lags overlap.
    """
    n = angle.shape[0]
    found = []
    lags = np.arange(min_lag, n - min_len + 1)
    # most lags have nothing under the limit at all: those are told for all lags at once
    candidates = lags[~(_diagonal_minima(angle, lags) >= limit_deg)]
    if smooth == 3 and angle.dtype == np.float64:   # every default: the walk compiled,
        from ._motif_kernel import diagonal_run_table    # the same runs and means
        table, means = diagonal_run_table(angle, candidates.astype(np.int64),
                                          float(limit_deg), int(min_len))
        return _suppress_neighbours(_run_rows(table, means))
    for lag in candidates.tolist():
        d = np.diagonal(angle, lag)
        for a, b in _smoothed_runs(d, smooth, limit_deg):
            if b - a >= min_len:
                found.append((lag, a, b, float(d[a:b].mean())))
    return _suppress_neighbours(found)


def anti_diagonal_runs(angle: np.ndarray, limit_deg: float, min_len: int, reach: int,
                       smooth: int) -> list[tuple[int, int, int, float]]:
    """Runs along anti-diagonals i + j = k of an angle matrix under ``limit_deg``.

    Returns (k, i_lo, i_hi, mean): pairs (i, k − i) for i in [i_lo, i_hi) with
    i < k − i, the run reaching within ``reach`` frames of the identity axis
    (i = k − i); its mirror half is [k − i_hi + 1, k − i_lo + 1).
    """
    n = angle.shape[0]
    flipped = angle[:, ::-1]
    found = []
    ks = np.arange(2 * min_len, max(2 * min_len, 2 * n - 2 * min_len))
    # the run must reach the axis: the innermost samples must be low already (told
    # for every anti-diagonal at once; most have none)
    near = _near_axis_minima(angle, 2 * reach + smooth)
    candidates = ks[~(near[ks] >= limit_deg)]
    if smooth == 3 and angle.dtype == np.float64:
        from ._motif_kernel import anti_diagonal_run_table
        table, means = anti_diagonal_run_table(angle, candidates.astype(np.int64),
                                               float(limit_deg), int(min_len), int(reach))
        return _suppress_neighbours(_run_rows(table, means))
    for k in candidates.tolist():
        # anti-diagonal k: pairs (i, k - i); flipped column n-1-(k-i)
        i0 = max(0, k - (n - 1))
        count = (k + 1) // 2 - i0          # elements with i < k - i
        if count < min_len:
            continue
        d = np.diagonal(flipped, (n - 1) - k)[:count]
        for a, b in _smoothed_runs(d, smooth, limit_deg):
            gap = (k - (i0 + b - 1)) - (i0 + b - 1)   # j - i at the inner end
            if b - a >= min_len and gap <= 2 * reach:
                found.append((k, i0 + a, i0 + b, float(d[a:b].mean())))
    return _suppress_neighbours(found)


def _diagonal_minima(angle: np.ndarray, lags: np.ndarray, block: int = 64) -> np.ndarray:
    """min of each off-diagonal ``angle[i, i + lag]``, (N, N), (L,) -> (L,); lags
    in blocks, so the gathered values stay small."""
    n = angle.shape[0]
    out = np.empty(lags.size)
    rows = np.arange(n)
    for s in range(0, lags.size, block):
        part = lags[s:s + block, None]
        cols = rows[None, :] + part
        values = angle[rows[None, :], np.minimum(cols, n - 1)]
        out[s:s + block] = np.where(cols < n, values, np.inf).min(axis=1)
    return out


def _near_axis_minima(angle: np.ndarray, count: int) -> np.ndarray:
    """For each anti-diagonal k = i + j, the least angle[i, j] among its ``count``
    pairs with i < j nearest the identity axis (j − i = 1, 3, … for odd k; 2, 4, …
    for even k). (N, N) -> (2N,); compiled (one numpy pass a gap was 1 ms a clip)."""
    from ._motif_kernel import near_axis_minima
    return near_axis_minima(np.ascontiguousarray(angle, dtype=np.float64), int(count))


def _suppress_neighbours(found):
    """Keep the best of runs that are the same stripe seen at neighbouring lags."""
    found = sorted(found, key=lambda r: (r[3] / max(1, r[2] - r[1]) ** 0.5, -(r[2] - r[1])))
    kept = []
    for r in found:
        lag, a, b, _ = r
        if any(abs(lag - k[0]) <= max(3, 0.15 * lag) and iou((a, b), (k[1], k[2])) > 0.3
               for k in kept):
            continue
        kept.append(r)
    return kept


def path_findings(runs, motif: str, limit: float) -> list[Finding]:
    return [Finding(motif, a, b, limit_score(mean, limit), a + lag, b + lag, float(lag))
            for lag, a, b, mean in runs]


def palindrome_findings(runs, motif: str, limit: float) -> list[Finding]:
    return [Finding(motif, lo, hi, limit_score(mean, limit), k - hi + 1, k - lo + 1, None,
                    extra={"centre": k / 2.0})
            for k, lo, hi, mean in runs]


def symmetric(zs_deg: np.ndarray, moving: np.ndarray, fps: float, p: MotifParams) -> list[Finding]:
    """Stretches where each moment is its own mirror image, while moving: runs
    of ``min_symmetric_s`` with Z*'s diagonal under ``symmetric_deg`` that are
    mostly motion (a squat rests a moment at the bottom and at the top, and
    stays one symmetric run; a held symmetric pose alone is stillness)."""
    diag = _smooth(np.diagonal(zs_deg), frames_in(p.smooth_s * 2, fps))
    out = []
    for a, b in _runs(diag < p.symmetric_deg):
        while a < b and not moving[a]:     # a run starts and ends in motion
            a += 1
        while b > a and not moving[b - 1]:
            b -= 1
        if b - a >= frames_in(p.min_symmetric_s, fps) and moving[a:b].mean() > 0.5:
            out.append(Finding("symmetric", a, b,
                               limit_score(float(np.diagonal(zs_deg)[a:b].mean()), p.symmetric_deg)))
    return out


#: candidate spots a state detector looks at, best first
MAX_STATE_SPOTS = 20000


def state_spots(angle: np.ndarray, limit: float, gap: int, radius: int) -> list[tuple[int, int, float]]:
    """Isolated local minima (i < j, j − i ≥ gap) under ``limit``: (i, j, angle)."""
    n = angle.shape[0]
    if n <= gap:
        return []
    i, j = np.nonzero(np.triu(angle < limit, gap))
    if i.size == 0:
        return []
    from ._motif_kernel import isolated_spots
    order = np.argsort(angle[i, j], kind="stable")
    rows, cols = i[order].astype(np.int64), j[order].astype(np.int64)
    kept = isolated_spots(rows, cols, n, int(radius), MAX_STATE_SPOTS)
    return [(a, b, float(angle[a, b])) for a, b in zip(rows[kept].tolist(), cols[kept].tolist())]


def _on_run(a: int, b: int, angle: np.ndarray, limit: float, length: int) -> bool:
    """Does (a, b) lie on a diagonal or anti-diagonal stretch of ``length`` under limit?"""
    n = angle.shape[0]
    lag = b - a
    d = np.diagonal(angle, lag)
    lo, hi = max(0, a - length), min(d.size, a + length + 1)
    if _longest_run(d[lo:hi] < limit) >= length:
        return True
    s = np.arange(-length, length + 1)
    ii, jj = a + s, b - s
    ok = (ii >= 0) & (jj < n) & (jj >= 0) & (ii < n) & (ii < jj)
    return _longest_run(angle[ii[ok], jj[ok]] < limit) >= length


def _longest_run(mask: np.ndarray) -> int:
    runs = _runs(mask)
    return max((b - a for a, b in runs), default=0)


def state_findings(angle, motif, limit, fps, p, exclude, reflected_diag=None) -> list[Finding]:
    gap = frames_in(p.min_state_gap_s, fps)
    w = frames_in(p.state_halfwidth_s, fps)
    path_len = frames_in(p.min_path_s, fps)
    n = angle.shape[0]
    out = []
    for a, b, value in state_spots(angle, limit, gap, radius=2 * w):
        if exclude[a] or exclude[b]:
            continue
        if reflected_diag is not None and (reflected_diag[a] < p.symmetric_deg
                                           or reflected_diag[b] < p.symmetric_deg):
            continue
        # a path or palindrome through the spot explains it; look at the path limit
        if _on_run(a, b, angle, limit=max(limit, p.path_deg), length=path_len):
            continue
        out.append(Finding(motif, max(0, a - w), min(n, a + w + 1), limit_score(value, limit),
                           max(0, b - w), min(n, b + w + 1), None))
    return out


def lag_profile(angle: np.ndarray, max_lag: int) -> np.ndarray:
    """Mean angle along each off-diagonal, lags 0..max_lag. (N, N) -> (max_lag + 1,)."""
    return np.array([np.diagonal(angle, lag).mean() for lag in range(max_lag + 1)])


def anti_phase(z_deg, zs_deg, fps: float, p: MotifParams) -> list[Finding]:
    """Windows with a Z cycle T and a Z* band at half of it; merged into intervals.

    Windows of ``anti_phase_window_s`` and its multiples up to
    ``anti_phase_max_window_s`` (a knee raise or a twist cycles in 2.5-4 s, a
    stride in 1 s), every 0.5 s. A window is anti-phase when its Z lag profile
    has a cycle T (:func:`first_cycle` under ``anti_phase_cycle_deg``), its Z*
    diagonal is not symmetric, and Z*'s profile at 0.4-0.6 T is either under
    ``anti_phase_band_deg`` and ``anti_phase_margin_deg`` under the Z* diagonal
    with Z at T under ``path_deg`` (gait: a copy-close cycle, a clean band), or
    under ``anti_phase_natural_band_deg`` and at least ``anti_phase_contrast_deg``
    under Z's profile there (natural alternating exercises: the mirrored pose
    returns at T/2, the pose itself does not; no copy, so no clean band).
    Findings carry ``extra["contrast"]`` (median Z − Z* at the half cycle) and
    ``extra["natural"]`` (most of its windows passed only the second rule)."""
    n = z_deg.shape[0]
    min_lag = frames_in(p.min_lag_s, fps)
    hop = max(1, frames_in(0.5, fps))
    marked = []
    for window in _anti_phase_windows(n, fps, p):
        max_lag = int(window / 1.5)
        starts = list(range(0, n - window + 1, hop))
        if starts[-1] != n - window:
            starts.append(n - window)
        pas = windowed_lag_profiles(z_deg, starts, window, max_lag)
        pbs = windowed_lag_profiles(zs_deg, starts, window, max_lag)
        for s, pa, pb in zip(starts, pas, pbs):
            cycle = first_cycle(pa, min_lag, p.anti_phase_cycle_deg, rise=p.path_deg / 2)
            if cycle is None:
                continue
            lo, hi = int(np.floor(0.4 * cycle)), int(np.ceil(0.6 * cycle))
            half = lo + int(np.argmin(pb[lo:hi + 1]))
            band, diag, contrast = pb[half], pb[0], pa[half] - pb[half]
            if diag <= p.symmetric_deg or band >= diag - p.anti_phase_margin_deg:
                continue
            clean = band < p.anti_phase_band_deg and pa[cycle] < p.path_deg
            natural = band < p.anti_phase_natural_band_deg and contrast >= p.anti_phase_contrast_deg
            if clean or natural:
                marked.append((s, s + window, cycle, band, diag, contrast, pa[half], not clean))
    out = []
    for group in _merge_windows(sorted(marked)):
        a, b = group[0][0], max(g[1] for g in group)
        period = float(np.median([g[2] for g in group]))
        band = float(np.mean([g[3] for g in group]))
        diag = float(np.mean([g[4] for g in group]))
        z_half = float(np.mean([g[6] for g in group]))
        # confidence: how far the band is under the limit (or under Z at the half
        # cycle, when that is higher), and how far under the Z* diagonal (the
        # contrast that makes it anti-phase and not symmetric)
        score = 0.5 * limit_score(band, max(p.anti_phase_band_deg, z_half)) + 0.5 * limit_score(band, diag)
        out.append(Finding("anti_phase", a, b, score, None, None, period,
                           extra={"contrast": float(np.median([g[5] for g in group])),
                                  "natural": bool(np.mean([g[7] for g in group]) > 0.5)}))
    return out


def _anti_phase_windows(n: int, fps: float, p: MotifParams) -> list[int]:
    """Window lengths (frames) of the anti-phase scan: the base window, then in
    steps of half of it up to the longest (so some window of a bout's own length
    fits inside it), none longer than the clip; [] if too short."""
    base = frames_in(p.anti_phase_window_s, fps)
    step = max(1, base // 2)
    longest = max(base, frames_in(p.anti_phase_max_window_s, fps))
    sizes = sorted({min(n, w) for w in range(base, longest + 1, step)})
    return [w for w in sizes if w >= 3 * frames_in(p.min_lag_s, fps)]


def windowed_lag_profiles(angle: np.ndarray, starts, window: int, max_lag: int) -> np.ndarray:
    """Lag profiles of the square windows angle[s:s+window, s:s+window]: row k,
    lag l = mean of angle[i, i + l] for i in [s_k, s_k + window − l). Running sums
    along each diagonal, so every window costs O(max_lag).
    (N, N), K starts -> (K, max_lag + 1)."""
    from ._motif_kernel import windowed_lag_profiles as compiled   # tests/ keep the numpy form
    return compiled(np.ascontiguousarray(angle, dtype=np.float64),
                    np.asarray(starts, dtype=np.int64), int(window), int(max_lag))


def first_cycle(profile: np.ndarray, min_lag: int, limit: float, rise: float) -> int | None:
    """The first local minimum of a lag profile past min_lag that is under limit
    and that the profile has risen more than ``rise`` to before it."""
    for lag in range(min_lag, profile.size - 1):
        if profile[lag] <= profile[lag - 1] and profile[lag] <= profile[lag + 1] \
                and profile[lag] < limit and profile[:lag].max() - profile[lag] > rise:
            return lag
    return None


def _merge_windows(marked):
    groups: list[list] = []
    for w in marked:
        if groups and w[0] <= groups[-1][-1][1]:
            groups[-1].append(w)
        else:
            groups.append([w])
    return groups


# ---- putting it together -----------------------------------------------------
def detect_motifs(z_deg: np.ndarray, zs_deg: np.ndarray, rapidity_dps: np.ndarray,
                  fps: float, params: MotifParams | None = None) -> list[Finding]:
    """Every motif in one clip's spectra.

    z_deg, zs_deg: (N, N) equivalent angles of Z and Z* in degrees; rapidity_dps:
    (N,) degrees per second; fps: the rate of these arrays. Returns findings
    sorted by start, frames at that rate.
    """
    p = params or MotifParams()
    z_deg = np.asarray(z_deg, dtype=np.float64)
    zs_deg = np.asarray(zs_deg, dtype=np.float64)
    _check_square("z_deg", z_deg)
    _check_square("zs_deg", zs_deg)
    n = z_deg.shape[0]
    if zs_deg.shape != z_deg.shape or np.shape(rapidity_dps) != (n,):
        raise ParameterError("z_deg, zs_deg and rapidity must describe the same frames")
    smooth = frames_in(p.smooth_s, fps)
    min_len = frames_in(p.min_path_s, fps)
    min_lag = frames_in(p.min_lag_s, fps)
    reach = frames_in(p.palindrome_reach_s, fps)

    still = stillness(z_deg, fps, p)
    still_mask = np.zeros(n, bool)
    for f in still:
        still_mask[f.start:f.end] = True
    moving = ~still_mask

    paths = [f for f in path_findings(diagonal_runs(z_deg, p.path_deg, min_len, min_lag, smooth),
                                      "path_repetition", p.path_deg)
             if not _mostly_still(f, still_mask)]
    reflected = path_findings(diagonal_runs(zs_deg, p.reflected_path_deg, min_len, min_lag, smooth),
                              "reflected_path_repetition", p.reflected_path_deg)
    sym = symmetric(zs_deg, moving, fps, p)
    palin = palindrome_findings(anti_diagonal_runs(z_deg, p.path_deg, min_len, reach, smooth),
                                "palindromic_repetition", p.path_deg)
    palin_anti = palindrome_findings(
        anti_diagonal_runs(zs_deg, p.reflected_path_deg, min_len, reach, smooth),
        "palindromic_anti_phase", p.reflected_path_deg)
    anti = anti_phase(z_deg, zs_deg, fps, p)
    paths = [f for f in paths if not _explained_by_anti_phase(f, anti, p)]
    zs_diag = _smooth(np.diagonal(zs_deg), smooth)
    symmetric_mask = np.zeros(n, bool)
    for f in sym:
        symmetric_mask[f.start:f.end] = True
    # symmetric motion makes Z* a copy of Z: its stripes are Z's, not reflections
    reflected = [f for f in reflected if not _explained_reflection(f, paths, anti)
                 and not _mostly(f, symmetric_mask) and not _mostly_still(f, still_mask)]
    periodic = paths + anti
    palin = [f for f in palin if not _still_or_periodic(f, still_mask, periodic)]
    palin_anti = [f for f in palin_anti if not _still_or_periodic(f, still_mask, periodic)
                  and not _explained_by(f, palin) and not _mostly(f, symmetric_mask)]
    periodic = [f for f in paths + anti]
    # in periodic motion poses recur by the cycle: no separate state repetitions
    cyclic = still_mask.copy()
    for f in periodic:
        if f.motif == "anti_phase" or (f.partner_start is not None and f.partner_start <= f.end + 1):
            cyclic[f.extent[0]:f.extent[1]] = True
    states = [f for f in state_findings(z_deg, "state_repetition", p.state_deg, fps, p, cyclic)
              if not _on_stripe(f, paths, z_deg, p.path_deg)]
    reflected_states = [f for f in state_findings(zs_deg, "reflected_state_repetition", p.state_deg,
                                                  fps, p, cyclic, reflected_diag=zs_diag)
                        if not _on_stripe(f, reflected, zs_deg, p.reflected_path_deg)]

    findings = still + paths + reflected + palin + palin_anti + anti + sym + states + reflected_states
    return sorted(_non_maximum(findings), key=lambda f: (f.start, f.motif))


def _on_stripe(spot: Finding, stripes: list[Finding], angle: np.ndarray, limit: float) -> bool:
    """Is a state spot part of an accepted path stripe: in its stretch, and joined to
    it by cells under ``limit`` (a stripe widens where the motion slows)?"""
    a = (spot.start + spot.end) // 2
    b = (spot.partner_start + spot.partner_end) // 2
    width = spot.end - spot.start
    for s in stripes:
        if not s.start - width <= a <= s.end + width:
            continue
        lag = int(round(s.period))
        lo, hi = sorted((a + lag, b))
        hi = min(hi, angle.shape[1] - 1)
        if lo <= hi and angle[a, lo:hi + 1].max() < limit:
            return True
    return False


def _mostly(f: Finding, mask) -> bool:
    """Is more than half of the finding's interval or of its partner under mask?"""
    return bool(mask[f.start:f.end].mean() > 0.5 or (
        f.partner_start is not None and mask[f.partner_start:f.partner_end].mean() > 0.5))


def _mostly_still(f: Finding, still_mask) -> bool:
    """A copy that is mostly a held pose makes no path repetition."""
    return (still_mask[f.start:f.end].mean() > 0.5
            or still_mask[f.partner_start:f.partner_end].mean() > 0.5)


def _explained_reflection(f: Finding, paths, anti) -> bool:
    lag = f.period
    for a in anti:
        if overlap_fraction(f.extent, a.extent) > 0.5:
            phase = (lag / a.period) % 1.0
            if abs(phase - 0.5) < 0.2:
                return True
    for q in paths:  # symmetric motion: Z* repeats what Z repeats
        if abs(q.period - lag) <= max(3, 0.15 * lag) and iou((f.start, f.end), (q.start, q.end)) > 0.3:
            return True
    return False


def _explained_by_anti_phase(f: Finding, anti, p: MotifParams) -> bool:
    """A natural anti-phase (its Z* band at T/2 far under Z there, its cycle no
    copy) explains the path repetition at T (or 2T) over the same stretch: the
    alternation is the motif. Gait, whose cycle is copy-close, keeps its path
    repetition beside it."""
    for a in anti:
        if not a.extra.get("natural"):
            continue
        if overlap_fraction(f.extent, a.extent) <= 0.5:
            continue
        if any(abs(f.period - k * a.period) <= 0.25 * k * a.period for k in (1, 2)):
            return True
    return False


def _still_or_periodic(f: Finding, still_mask, periodic) -> bool:
    centre = int(f.extra.get("centre", (f.start + f.end) / 2))
    if still_mask[min(centre, still_mask.size - 1)]:
        return True
    for q in periodic:
        period = q.period or 0
        lo, hi = q.extent
        if lo <= centre < hi and period and (f.extent[1] - f.extent[0]) <= 2.5 * period:
            return True
    return False


def _explained_by(f: Finding, others) -> bool:
    return any(iou(f.extent, o.extent) > 0.5 for o in others)


def overlap_fraction(a, b) -> float:
    """Fraction of a covered by b."""
    inter = max(0, min(a[1], b[1]) - max(a[0], b[0]))
    return inter / max(1, a[1] - a[0])


def _non_maximum(findings: list[Finding]) -> list[Finding]:
    """One finding per motif per stretch: of those whose extents overlap by half, the
    best; stripes of one cycle that follow on from each other become one."""
    out: list[Finding] = []
    for f in sorted(findings, key=lambda f: -f.score):
        same = [k for k, o in enumerate(out) if o.motif == f.motif]
        if any(iou(out[k].extent, f.extent) >= 0.5 for k in same):
            continue
        chained = [k for k in same if _same_cycle(out[k], f)]
        if chained:
            out[chained[0]] = _chain(out[chained[0]], f)
            continue
        out.append(f)
    return out


def _same_cycle(a: Finding, b: Finding) -> bool:
    """Stripes at nearly one lag whose stretches overlap or touch: one periodic run."""
    if not a.period or not b.period or a.partner_start is None or b.partner_start is None:
        return False
    close = abs(a.period - b.period) <= 0.2 * max(a.period, b.period)
    return close and max(a.start, b.start) <= min(a.end, b.end) + 0.5 * a.period


def _chain(a: Finding, b: Finding) -> Finding:
    start, end = min(a.start, b.start), max(a.end, b.end)
    lag = a.period
    frames = max(a.partner_end, b.partner_end)
    return replace(a, start=start, end=end, partner_start=int(start + lag),
                   partner_end=int(min(frames, end + lag)))


# ---- descriptors -------------------------------------------------------------------
DESCRIPTOR_LAGS_S = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0)
#: 9 motifs × (coverage, best score) + Z and Z* lag profiles + rapidity: fixed length
DESCRIPTOR_SIZE = 2 * len(MOTIFS) + 2 * len(DESCRIPTOR_LAGS_S) + 1 + 2


def descriptor(findings: list[Finding], z_deg: np.ndarray, zs_deg: np.ndarray,
               rapidity_dps: np.ndarray, fps: float, start: int = 0, end: int | None = None
               ) -> np.ndarray:
    """A fixed-length summary of [start, end): per motif the fraction covered and the
    best score; the Z and Z* lag profiles (as 1 − θ/90) at fixed lags in seconds
    (Z* at lag 0 too); mean and spread of rapidity (log-scaled). -> (DESCRIPTOR_SIZE,)
    float32."""
    end = z_deg.shape[0] if end is None else end
    length = max(1, end - start)
    out = []
    for motif in MOTIFS:
        cover = np.zeros(length, bool)
        best = 0.0
        for f in findings:
            if f.motif != motif:
                continue
            for lo, hi in ((f.start, f.end), (f.partner_start, f.partner_end)):
                if lo is None:
                    continue
                lo, hi = max(lo, start), min(hi, end)
                if hi > lo:
                    cover[lo - start:hi - start] = True
                    best = max(best, f.score)
        out += [cover.mean(), best]
    za, zb = z_deg[start:end, start:end], zs_deg[start:end, start:end]
    lags = [frames_in(s, fps) for s in DESCRIPTOR_LAGS_S]
    for m, with_zero in ((za, False), (zb, True)):
        for lag in ([0] if with_zero else []) + lags:
            value = np.diagonal(m, lag).mean() if lag < m.shape[0] else 90.0
            out.append(1.0 - min(value, 90.0) / 90.0)
    rap = np.asarray(rapidity_dps[start:end], dtype=np.float64)
    out += [np.log1p(rap.mean()) / 6.0, np.log1p(rap.std()) / 6.0]
    return np.asarray(out, dtype=np.float32)


# ---- a whole clip ---------------------------------------------------------------
@dataclass
class MotifResult:
    """Motifs of one clip at its own frame rate: segments [(start, end)], findings,
    one descriptor per segment and one for the clip."""

    clip: str
    fps: float
    frames: int
    segments: list[tuple[int, int]]
    findings: list[Finding]
    segment_descriptors: np.ndarray
    clip_descriptor: np.ndarray
    params: MotifParams

    def to_dict(self) -> dict:
        return {"clip": self.clip, "fps": self.fps, "frames": self.frames,
                "segments": [{"start": int(a), "end": int(b)} for a, b in self.segments],
                "motifs": [f.to_dict() for f in self.findings]}


#: Longest stretch analysed as one spectrum (analysis frames); longer takes are
#: cut into overlapping windows, so memory stays O(window²) whatever the length.
MAX_ANALYSIS_FRAMES = 1800
WINDOW_OVERLAP_S = 15.0


def analysis_frames(frames: int, fps: float, target_fps: float) -> np.ndarray:
    """Indices of the frames analysed: evenly spaced at about ``target_fps``, the
    first and last included, and symmetric under time reversal. -> (M,) int."""
    if frames < 2:
        return np.zeros(max(frames, 1), dtype=np.intp)
    count = max(2, int(round((frames - 1) * min(1.0, target_fps / fps))) + 1)
    return np.rint(np.linspace(0, frames - 1, count)).astype(np.intp)


def analyse_clip(clip, params: MotifParams | None = None, joints="paper",
                 root: str = "heading-free", metric: str = "paper",
                 spectra=None) -> MotifResult:
    """Segments, motifs and descriptors of a clip (frames at the clip's rate).
    ``spectra``: the clip's stored spectrum (:class:`bmsdb.spectra.stored.StoredSpectra`),
    read instead of computing Z and Z* from the states (the same findings)."""
    from .kinematics import mirror_permutation
    from .spectra import bilateral_spectra, equivalent_angle, rapidity as spectra_rapidity

    p = params or MotifParams()
    q, names = clip.states(joints, root)
    twins = mirror_permutation(clip.skeleton, names)
    idx = analysis_frames(clip.frames, clip.fps, p.analysis_fps)
    rate = (len(idx) - 1) / ((clip.frames - 1) / clip.fps) if clip.frames > 1 else clip.fps
    rapidity = _block_mean(spectra_rapidity(q, clip.fps, metric=metric, unit="deg/s"), idx)
    windows = _windows(len(idx), rate)
    if spectra is not None:
        spectra.check_serves(idx, metric=metric, joints=joints, root=root, params=p)
    findings: list[Finding] = []
    segments: list[tuple[int, int]] = []
    descriptors = []
    for w0, w1 in windows:
        if spectra is not None:
            z_deg, zs_deg = spectra.window(w0, w1)
        else:
            z, zs = bilateral_spectra(q[idx[w0:w1]], twins=twins, metric=metric, dtype=np.float32)
            z_deg = equivalent_angle(1.0 - z.astype(np.float64), metric)
            zs_deg = equivalent_angle(1.0 - zs.astype(np.float64), metric)
        found = detect_motifs(z_deg, zs_deg, rapidity[w0:w1], rate, p)
        keep_lo, keep_hi = _window_core(w0, w1, windows, len(idx), rate)
        findings += [_shift(f, w0) for f in found if keep_lo <= f.start + w0 < keep_hi]
        for a, b in segment(z_deg, rate):
            if keep_lo <= a + w0 < keep_hi:
                segments.append((a + w0, b + w0))
                descriptors.append(descriptor(found, z_deg, zs_deg, rapidity[w0:w1], rate, a, b))
        if len(windows) == 1:
            clip_descriptor = descriptor(found, z_deg, zs_deg, rapidity, rate)
    if len(windows) > 1:
        clip_descriptor = np.mean(descriptors, axis=0).astype(np.float32)
    findings = _non_maximum(findings)
    at_clip_rate = [_to_clip_frames(f, idx, clip.frames) for f in findings]
    return MotifResult(clip.name, clip.fps, clip.frames, _segments_to_clip(segments, idx, clip.frames),
                       sorted(at_clip_rate, key=lambda f: (f.start, f.motif)),
                       np.asarray(descriptors, dtype=np.float32).reshape(-1, DESCRIPTOR_SIZE),
                       clip_descriptor, p)


def _block_mean(x: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Mean of x over the frames each analysis frame stands for."""
    edges = np.concatenate([[0], (idx[1:] + idx[:-1] + 1) // 2, [x.size]])
    sums = np.add.reduceat(x, edges[:-1]) if x.size else np.zeros(idx.size)
    return sums / np.maximum(1, np.diff(edges))


def _windows(m: int, rate: float) -> list[tuple[int, int]]:
    if m <= MAX_ANALYSIS_FRAMES:
        return [(0, m)]
    overlap = int(WINDOW_OVERLAP_S * rate)
    step = MAX_ANALYSIS_FRAMES - overlap
    starts = list(range(0, m - MAX_ANALYSIS_FRAMES, step)) + [m - MAX_ANALYSIS_FRAMES]
    return [(s, s + MAX_ANALYSIS_FRAMES) for s in starts]


def _window_core(w0, w1, windows, m, rate):
    """The part of a window whose findings it owns (halfway into each overlap)."""
    k = windows.index((w0, w1))
    lo = 0 if k == 0 else (windows[k - 1][1] + w0) // 2
    hi = m if k == len(windows) - 1 else (w1 + windows[k + 1][0]) // 2
    return lo, hi


def _shift(f: Finding, by: int) -> Finding:
    return replace(f, start=f.start + by, end=f.end + by,
                   partner_start=None if f.partner_start is None else f.partner_start + by,
                   partner_end=None if f.partner_end is None else f.partner_end + by)


def _to_clip_frames(f: Finding, idx: np.ndarray, frames: int) -> Finding:
    """Analysis frames -> clip frames ([start, end) maps to [idx[start], idx[end-1]+1))."""
    def lo(x):
        return None if x is None else int(idx[min(x, idx.size - 1)])

    def hi(x):
        return None if x is None else int(min(frames, idx[min(x, idx.size) - 1] + 1))

    step = (frames - 1) / max(1, idx.size - 1)
    return replace(f, start=lo(f.start), end=hi(f.end), partner_start=lo(f.partner_start),
                   partner_end=hi(f.partner_end),
                   period=None if f.period is None else f.period * step)


def _segments_to_clip(segments, idx, frames):
    out = []
    for a, b in sorted(segments):
        start = int(idx[a])
        end = frames if b >= idx.size else int(idx[b])
        if out and start < out[-1][1]:
            start = out[-1][1]
        if end > start:
            out.append((start, end))
    if out:
        out[0] = (0, out[0][1])
        out[-1] = (out[-1][0], frames)
    return out
