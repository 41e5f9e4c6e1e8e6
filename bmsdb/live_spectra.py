"""The bilateral spectrum of a stream, one frame at a time, and motif detectors
that run on it as it grows (the paper's §5.2; pure array code, nothing printed).

:class:`RollingSpectrum` keeps the last ``window`` states (J joints, unit
quaternions) in a ring. Each :meth:`~RollingSpectrum.push` adds one row of Z
and of Z* — the new frame against every frame in the window and against its
mirror image — in one pass over the window's states (J, 4, W) with the
inner loop of the paper metric's compiled kernel (the one
:func:`bmsdb.spectra.bilateral_spectra` uses) — O(W·J) per frame, the past
never recomputed. Z* is symmetric when twins weigh the same
(D(a, b*) = D(a*, b)), so that one product gives the row and the column. The
rows equal :func:`bmsdb.spectra.bilateral_spectra` of the same window.

:class:`LiveMotifs` takes each row (as equivalent angles, degrees) and keeps
just enough running state per lag and per frame to report motifs as soon as
the offline detectors of :mod:`bmsdb.motifs` would find them in the prefix
seen so far, with the same thresholds (:class:`~bmsdb.motifs.MotifParams`):

``stillness``
    the radius of each frame's neighbourhood in Z (every pose within
    ``still_deg`` of every other over ``min_still_s``), known ``min_still_s/2``
    after the frame; begins at once, ends when no later still frame can join.
``anti_phase``
    the newest window of ``anti_phase_window_s`` (shorter at the start of a
    take, as the offline detector does for a short clip) is judged every frame
    from running sums along the diagonals of Z and Z* (its lag profiles in
    O(lags)): a Z cycle T and a Z* band at 0.4–0.6 T.
``path_repetition`` / ``reflected_path_repetition``
    per lag, the running stretch of the diagonal of Z / Z* (smoothed as
    offline) under its limit; a repetition begins when the second occurrence
    has lasted ``min_path_s``. Neighbouring lags of one stripe are one event.
    A reflected path that anti-phase or symmetric motion explains (as offline)
    is not reported, or is withdrawn (``end`` with ``explained_by``).
``symmetric``
    the smoothed diagonal of Z* under ``symmetric_deg`` for
    ``min_symmetric_s`` while the body moves.

``palindromic_repetition`` / ``palindromic_anti_phase``
    per anti-diagonal of Z / Z*, the running stretch from the identity axis
    outwards (each anti-diagonal gains one element a frame); a palindrome begins
    when the reversed half has lasted ``min_path_s``; neighbouring anti-diagonals
    of one stripe are one event; those offline explains away (stillness,
    periodic motion, a plain palindrome, symmetric motion) are not reported.

Events are :class:`LiveEvent` in analysis frames of the take (0-based, end
exclusive); the session turns them into seconds. State repetitions (isolated
spots) are not detected live.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .errors import ParameterError
from .motifs import Finding, MotifParams, first_cycle, frames_in, iou, overlap_fraction, limit_score
from ._kernel_cache import renew_stale
from .spectra import kernels as spectra_kernels
from .spectra.kernels import add_abs_dots_two_rows
from .spectra.metrics import check_twins, equivalent_angle, normalized_weights

# _two_rows compiles spectra.kernels' loop into it, which numba's cache does not see
renew_stale(__file__, spectra_kernels.__file__)

#: (w, x, y, z) -> (w, x, −y, −z): the mirror of one rotation
_MIRROR_SIGNS = np.array([1.0, 1.0, -1.0, -1.0])


@njit(fastmath=True, cache=True, nogil=True)
def _two_rows(b, probe, w, n, row0, row1):  # pragma: no cover - compiled
    """row0[j], row1[j] = Σ_k w[k]·|probe[0 or 1, k]·b[k, :, j]| for j < n: the paper
    kernel's inner loop (both rows share each load of b), serial — a thread pool
    costs more than two rows of work."""
    for j in range(n):
        row0[j] = 0.0
        row1[j] = 0.0
    for k in range(b.shape[0]):
        add_abs_dots_two_rows(
            row0, row1, b, k, 0, n, probe[0, k, 0], probe[0, k, 1], probe[0, k, 2],
            probe[0, k, 3], probe[1, k, 0], probe[1, k, 1], probe[1, k, 2], probe[1, k, 3], w[k])


class RollingSpectrum:
    """Z and Z* of the last ``window`` frames of a stream (paper metric).

    ``twins`` (J,): the mirror permutation of the joints; ``weights`` (J,) or
    None, equal for twins. Memory: the states (J, 4, W) and, with
    ``keep_matrix``, the two W×W spectra in ring order (for :meth:`matrices`).
    """

    def __init__(self, twins, window: int, *, weights=None, keep_matrix: bool = True):
        self.twins = check_twins(twins)
        n_joints = self.twins.shape[0]
        if not (isinstance(window, (int, np.integer)) and window >= 2):
            raise ParameterError(f"the window must be at least 2 frames, got {window!r}")
        self.w = normalized_weights(weights, n_joints)
        if not np.allclose(self.w, self.w[self.twins], rtol=1e-12, atol=0.0):
            raise ParameterError("a rolling Z* needs each joint and its twin to weigh the same")
        self.window = int(window)
        self.joints = n_joints
        # laid out as the paper kernel reads its columns: (sides, J, 4, frames)
        self._ring = np.zeros((1, n_joints, 4, self.window))
        self._probe = np.zeros((2, n_joints, 4))
        self._out = np.zeros((1, 2, self.window))
        self._count = 0                        # frames pushed so far
        self.keep_matrix = keep_matrix
        if keep_matrix:
            self._z = np.zeros((self.window, self.window))
            self._zs = np.zeros((self.window, self.window))

    @property
    def count(self) -> int:
        """Frames pushed since the start."""
        return self._count

    @property
    def size(self) -> int:
        """Frames in the window now: min(count, window)."""
        return min(self._count, self.window)

    def _order(self) -> np.ndarray:
        """Ring slots of the window's frames, oldest first."""
        n = self.size
        head = self._count % self.window if self._count > self.window else 0
        return (np.arange(n) + head) % self.window

    def push(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Add one frame's states (J, 4). -> (z, zs), each (size,), oldest frame
        first and the new frame last: Z and Z* of the new frame against the window
        (itself included)."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (self.joints, 4):
            raise ParameterError(f"a frame's states must have shape ({self.joints}, 4), "
                                 f"got {q.shape}")
        slot = self._count % self.window
        self._ring[0, :, :, slot] = q
        self._count += 1
        # two rows against the window: the frame (-> Z) and its mirror (-> Z*, as
        # D(a*, b) = D(a, b*))
        self._probe[0] = q
        self._probe[1] = q[self.twins] * _MIRROR_SIGNS
        filled = self.size
        _two_rows(self._ring[0], self._probe, self.w, filled, self._out[0, 0], self._out[0, 1])
        order = self._order()
        z, zs = self._out[0, 0][order], self._out[0, 1][order]
        if self.keep_matrix:
            self._z[slot, order] = z
            self._z[order, slot] = z
            self._zs[slot, order] = zs
            self._zs[order, slot] = zs
        return z, zs

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """(Z, Z*) of the window now, oldest frame first: two (size, size) copies."""
        if not self.keep_matrix:
            raise ParameterError("this rolling spectrum keeps no matrix (keep_matrix=False)")
        order = self._order()
        return self._z[np.ix_(order, order)], self._zs[np.ix_(order, order)]


# ---- events -----------------------------------------------------------------------
@dataclass
class LiveEvent:
    """``kind`` begin | update | end of an occurrence (a :class:`~bmsdb.motifs.Finding`
    in analysis frames of the take, 0-based, end exclusive); ``at`` the frame whose
    row made the event."""

    kind: str
    at: int
    finding: Finding


@dataclass
class _Open:
    """A motif occurrence being followed: its interval so far and bookkeeping."""

    motif: str
    start: int
    end: int
    score: float
    lag: int | None = None
    mean: float = 0.0
    period: float | None = None
    reported: int = 0                 # end at the last begin/update event
    marks: list = field(default_factory=list)
    lags: set = field(default_factory=set)
    live: bool = True                 # reported (False: held back, explained)


class _DiagonalRuns:
    """Per lag, the running stretch of one spectrum's diagonal under a limit,
    smoothed as :func:`bmsdb.motifs.diagonal_runs` smooths (centred, width 3,
    so a value is judged one frame after it arrives)."""

    def __init__(self, lags: int, limit: float, smooth: int):
        if smooth != 3:
            raise ParameterError("the live detector smooths diagonals over 3 frames "
                                 f"(smooth_s·analysis_fps = 3), got {smooth}")
        self.limit = limit
        self.prev1 = np.zeros(lags)
        self.prev2 = np.zeros(lags)
        self.start = np.full(lags, -1, np.int64)   # run start (row index) or −1
        self.total = np.zeros(lags)                # sum of raw values in the run
        self.lags = lags

    def step(self, g: int, diag_new: np.ndarray):
        """Frame g's row as diagonal values: diag_new[k] = angle[g − k, g] for
        k < len(diag_new). Judges position g − 1 − k of each lag k. Returns the
        lags whose run is open after this step."""
        m = min(diag_new.size, self.lags)
        new = np.zeros(self.lags)
        new[:m] = diag_new[:m]
        k = np.arange(self.lags)
        count = g - k + 1                  # elements of diagonal k so far
        judged = count >= 2                # position g − 1 − k exists
        three = count >= 3
        smooth = (self.prev1 + new + np.where(three, self.prev2, 0.0)) / np.where(three, 3.0, 2.0)
        low = judged & (smooth < self.limit)
        pos = g - 1 - k
        in_run = self.start >= 0
        closing = in_run & ~low & judged
        self.start[closing] = -1
        self.total[closing] = 0.0
        opening = low & ~in_run
        self.start[opening] = pos[opening]
        self.total[low] += self.prev1[low]
        self.prev2, self.prev1 = self.prev1, new
        return np.flatnonzero(self.start >= 0)

    def run_of(self, lag: int, g: int) -> tuple[int, int, float]:
        """(start, end, mean) of lag's open run after step g."""
        a = int(self.start[lag])
        b = g - lag       # positions up to g − 1 − lag are judged
        return a, b, float(self.total[lag] / max(1, b - a))


class _AntiDiagonalRuns:
    """Per anti-diagonal k = i + j, the running stretch of one spectrum under a
    limit from its centre outwards, smoothed as :func:`bmsdb.motifs.anti_diagonal_runs`
    smooths (centred, width 3). Frame g's row puts the next element, (g − gap, g),
    on anti-diagonal 2g − gap for every gap ≥ 1: each anti-diagonal grows away
    from the identity axis by one element a frame. A run counts only when it
    starts within ``2·reach`` frames of the axis (as offline)."""

    def __init__(self, window: int, limit: float, reach: int, smooth: int):
        if smooth != 3:
            raise ParameterError("the live detector smooths anti-diagonals over 3 frames "
                                 f"(smooth_s·analysis_fps = 3), got {smooth}")
        self.limit, self.reach, self.window = limit, reach, window
        size = self.size = 2 * window + 8          # slots, by k modulo size
        self.prev1 = np.zeros(size)
        self.prev2 = np.zeros(size)
        self.count = np.zeros(size, np.int64)
        self.start_gap = np.full(size, -1, np.int64)   # gap of the run's innermost element
        self.last_gap = np.full(size, -1, np.int64)    # gap of its outermost judged element
        self.total = np.zeros(size)
        self.length = np.zeros(size, np.int64)

    def step(self, g: int, diag_new: np.ndarray):
        """Frame g's row as diagonal values, diag_new[gap] = angle[g − gap, g].
        Returns (anti-diagonals whose run just grew, anti-diagonals whose run
        just ended), as k arrays."""
        m = min(diag_new.size, self.window)
        gaps = np.arange(1, m)
        ks = 2 * g - gaps
        slot = ks % self.size
        fresh = gaps <= 2                              # first element of anti-diagonal k
        for arr, value in ((self.prev1, 0.0), (self.prev2, 0.0), (self.count, 0),
                           (self.start_gap, -1), (self.last_gap, -1), (self.total, 0.0),
                           (self.length, 0)):
            arr[slot[fresh]] = value
        new = diag_new[gaps]
        count = self.count[slot] + 1
        judged = count >= 2                            # the element before the new one
        three = count >= 3
        smooth = (self.prev1[slot] + new + np.where(three, self.prev2[slot], 0.0)) \
            / np.where(three, 3.0, 2.0)
        low = judged & (smooth < self.limit)
        judged_gap = gaps - 2
        in_run = self.start_gap[slot] >= 0
        closing = in_run & judged & ~low
        opening = low & ~in_run & (judged_gap <= 2 * self.reach)
        growing = low & (in_run | opening)
        s_open, s_grow = slot[opening], slot[growing]
        self.start_gap[s_open] = judged_gap[opening]
        self.total[s_open] = 0.0
        self.length[s_open] = 0
        self.total[s_grow] += self.prev1[s_grow]
        self.length[s_grow] += 1
        self.last_gap[s_grow] = judged_gap[growing]
        ended = list(ks[closing])
        # an anti-diagonal whose next element would fall out of the window ends here
        leaving = in_run & ~closing & (gaps + 2 >= self.window)
        ended += list(ks[leaving])
        self.prev2[slot] = self.prev1[slot]
        self.prev1[slot] = new
        self.count[slot] = count
        done = np.array(ended, dtype=np.int64)
        grown = ks[growing]
        return grown, done

    def run_of(self, k: int) -> tuple[int, int, float, int]:
        """(lo, hi, mean, length) of anti-diagonal k's run: pairs (i, k − i) for
        i in [lo, hi), as :func:`bmsdb.motifs.palindrome_findings` reads them."""
        slot = k % self.size
        inner = (k - int(self.start_gap[slot])) // 2
        outer = (k - int(self.last_gap[slot])) // 2
        n = int(self.length[slot])
        return outer, inner + 1, float(self.total[slot] / max(1, n)), n

    def close(self, k: int) -> None:
        slot = k % self.size
        self.start_gap[slot] = -1
        self.length[slot] = 0


class LiveMotifs:
    """Incremental motif detection over the rows of a rolling spectrum.

    ``fps``: the analysis rate; ``window``: the rolling window (frames), the
    longest lag followed. :meth:`step` takes frame g's rows in degrees (oldest
    first, frame g last) and returns the events they complete."""

    def __init__(self, fps: float, window: int, params: MotifParams | None = None,
                 update_s: float = 1.0):
        p = self.p = params or MotifParams()
        self.fps = float(fps)
        self.window = int(window)
        self.half = max(1, frames_in(p.min_still_s, fps) // 2)
        self.min_still = frames_in(p.min_still_s, fps)
        self.min_len = frames_in(p.min_path_s, fps)
        self.min_lag = frames_in(p.min_lag_s, fps)
        self.sym_smooth = frames_in(p.smooth_s * 2, fps)
        self.min_sym = frames_in(p.min_symmetric_s, fps)
        self.ap_window = frames_in(p.anti_phase_window_s, fps)
        self.ap_hop = max(1, frames_in(0.5, fps))
        self.ap_lags = int(self.ap_window / 1.5)
        self.update_every = max(1, frames_in(update_s, fps))
        smooth = frames_in(p.smooth_s, fps)
        self.z_runs = _DiagonalRuns(self.window, p.path_deg, smooth)
        self.zs_runs = _DiagonalRuns(self.window, p.reflected_path_deg, smooth)
        reach = frames_in(p.palindrome_reach_s, fps)
        self.z_anti = _AntiDiagonalRuns(self.window, p.path_deg, reach, smooth)
        self.zs_anti = _AntiDiagonalRuns(self.window, p.reflected_path_deg, reach, smooth)
        # per-frame history, by frame index modulo the ring
        self.ring = self.window + 4 * self.ap_window
        self.radius = np.full(self.ring, np.inf)
        self.still = np.zeros(self.ring, bool)
        self.zs_diag = np.zeros(self.ring)
        self.symmetric_mask = np.zeros(self.ring, bool)
        band = 2 * self.half + 1
        self.band = np.zeros((band, band))       # band[j % band, m] = z[j, j − m]
        lag_ring = self.ap_window + self.ap_lags + 2
        self.cum_z = np.zeros((lag_ring, self.ap_lags + 1))   # cumulative diagonal sums
        self.cum_zs = np.zeros((lag_ring, self.ap_lags + 1))
        self.g = -1
        self.open: dict[str, list[_Open]] = {m: [] for m in (
            "stillness", "anti_phase", "path_repetition", "reflected_path_repetition",
            "symmetric", "palindromic_repetition", "palindromic_anti_phase")}
        self.ended: list[_Open] = []             # recent, for explanations
        self._still_run: list[int] | None = None  # [first still radius frame, last]
        self._sym_run: int | None = None

    # ---- history helpers ---------------------------------------------------------
    def _mask(self, mask: np.ndarray, a: int, b: int) -> np.ndarray:
        lo = max(a, self.g - self.ring + 1, 0)
        hi = min(b, self.g + 1)
        if hi <= lo:
            return np.zeros(0, bool)
        return mask[np.arange(lo, hi) % self.ring]

    def _mostly(self, mask, f: _Open) -> bool:
        parts = [(f.start, f.end)]
        if f.lag is not None:
            parts.append((f.start + f.lag, f.end + f.lag))
        return any((m := self._mask(mask, a, b)).size and m.mean() > 0.5 for a, b in parts)

    # ---- one frame --------------------------------------------------------------
    def step(self, z_deg: np.ndarray, zs_deg: np.ndarray) -> list[LiveEvent]:
        """Frame g's rows (degrees, (size,) each, frame g last) -> events."""
        self.g += 1
        g = self.g
        diag_z = z_deg[::-1]
        diag_zs = zs_deg[::-1]
        events: list[LiveEvent] = []
        self._band_row(g, diag_z)
        self.zs_diag[g % self.ring] = diag_zs[0]
        self._cumulate(g, diag_z, diag_zs)
        events += self._stillness(g)
        events += self._symmetric(g)
        events += self._anti_phase(g)
        events += self._paths(g, diag_z, diag_zs)
        events += self._palindromes(g, diag_z, diag_zs)
        return events

    def finish(self) -> list[LiveEvent]:
        """The take is over: end every open occurrence at what was seen."""
        out = []
        for motif, items in self.open.items():
            for f in items:
                if f.live:
                    out.append(self._event("end", f))
            items.clear()
        return out

    def _event(self, kind: str, f: _Open, **extra) -> LiveEvent:
        f.reported = f.end
        if f.motif.startswith("palindromic"):
            # lag is the anti-diagonal k: the phrase [start, end), backwards at [k − end + 1, k − start + 1)
            f.reported = f.end - f.start
            extra.setdefault("centre", f.lag / 2.0)
            return LiveEvent(kind, self.g, Finding(f.motif, f.start, f.end, round(float(f.score), 4),
                                                   f.lag - f.end + 1, f.lag - f.start + 1, None,
                                                   extra))
        partner = (None, None) if f.lag is None else (f.start + f.lag,
                                                      min(self.g + 1, f.end + f.lag))
        period = f.period if f.period is not None else (None if f.lag is None else float(f.lag))
        return LiveEvent(kind, self.g, Finding(f.motif, f.start, f.end, round(float(f.score), 4),
                                               partner[0], partner[1], period, extra))

    def _growth(self, f: _Open) -> list[LiveEvent]:
        return [self._event("update", f)] if f.live and f.end - f.reported >= self.update_every else []

    # ---- stillness ---------------------------------------------------------------
    def _band_row(self, g: int, diag_z: np.ndarray) -> None:
        size = self.band.shape[0]
        row = np.full(size, np.inf)
        m = min(size, diag_z.size)
        row[:m] = diag_z[:m]
        self.band[g % size] = row

    def _stillness(self, g: int) -> list[LiveEvent]:
        half, size = self.half, self.band.shape[0]
        t = g - half
        if t < half:
            return []
        # z[t, t − m] from row t; z[t, j] for j > t from row j (Z is symmetric)
        own = self.band[t % size, :half + 1]
        later = [self.band[j % size, j - t] for j in range(t + 1, g + 1)]
        radius = float(max(own.max(), max(later)))
        self.radius[t % self.ring] = radius
        out = []
        items = self.open["stillness"]
        run = self._still_run
        if run is not None and t > run[1] + 2 * half + 1:    # no later still frame can join
            if items:
                f = items.pop()
                f.end = run[1] + half + 1
                f.score = self._still_score(f.start, f.end)
                self.ended.append(f)
                out.append(self._event("end", f))
            run = self._still_run = None
        if radius < self.p.still_deg:
            if run is None:
                run = self._still_run = [t, t]
            else:
                run[1] = t                  # offline merges grown runs that touch
        if run is None or run[1] != t:
            return out
        a, b = max(0, run[0] - half), min(g + 1, run[1] + half + 1)
        known = min(b, t + 1)            # radii after t are not known yet
        if items:
            f = items[0]
            f.end, f.score = b, self._still_score(a, known)
            out += self._growth(f)
        elif b - a >= self.min_still:
            f = _Open("stillness", a, b, self._still_score(a, known))
            items.append(f)
            out.append(self._event("begin", f))
        else:
            return out
        self._mark(self.still, a, b)
        return out

    def _still_score(self, a: int, b: int) -> float:
        r = self._mask(self.radius, a, b)
        r = r[np.isfinite(r)]
        return limit_score(float(r.mean()), self.p.still_deg) if r.size else 0.0

    def _mark(self, mask: np.ndarray, a: int, b: int) -> None:
        lo = max(a, self.g - self.ring + 1, 0)
        if b > lo:
            mask[np.arange(lo, b) % self.ring] = True

    # ---- symmetric motion ---------------------------------------------------------
    def _symmetric(self, g: int) -> list[LiveEvent]:
        width = self.sym_smooth
        ahead = (width - 1) // 2                  # future frames _smooth's centred mean takes
        t = g - max(ahead, self.half)             # judged once stillness is known there
        if t < 0:
            return []
        lo = max(0, t - (width - 1 - ahead))
        vals = self._mask(self.zs_diag, lo, t + ahead + 1)
        smooth = float(vals.mean())
        moving = not self.still[t % self.ring]
        out = []
        items = self.open["symmetric"]
        if smooth < self.p.symmetric_deg and moving:
            if self._sym_run is None:
                self._sym_run = t
            a, b = self._sym_run, t + 1
            score = limit_score(float(self._mask(self.zs_diag, a, b).mean()), self.p.symmetric_deg)
            if items:
                items[0].end, items[0].score = b, score
                out += self._growth(items[0])
            elif b - a >= self.min_sym:
                f = _Open("symmetric", a, b, score)
                items.append(f)
                out.append(self._event("begin", f))
            if b - a >= self.min_sym:
                self._mark(self.symmetric_mask, a, b)
        else:
            self._sym_run = None
            if items:
                f = items.pop()
                self.ended.append(f)
                out.append(self._event("end", f))
        return out

    # ---- anti-phase ------------------------------------------------------------------
    def _cumulate(self, g: int, diag_z: np.ndarray, diag_zs: np.ndarray) -> None:
        """cum[g][k] = Σ over j ≤ g of angle[j − k, j] (lags 0..ap_lags)."""
        size = self.cum_z.shape[0]
        lags = self.ap_lags + 1
        for cum, diag in ((self.cum_z, diag_z), (self.cum_zs, diag_zs)):
            add = np.zeros(lags)
            m = min(lags, diag.size)
            add[:m] = diag[:m]
            cum[g % size] = (cum[(g - 1) % size] if g else 0.0) + add

    def _profiles(self, s: int, n: int, lags: int) -> tuple[np.ndarray, np.ndarray]:
        """Lag profiles (mean angle per lag 0..lags) of Z and Z* over frames [s, n)."""
        size = self.cum_z.shape[0]
        k = np.arange(lags + 1)
        before = s + k - 1                         # cum up to the frame before lag k's first
        out = []
        for cum in (self.cum_z, self.cum_zs):
            top = cum[(n - 1) % size, :lags + 1]
            low = np.where(before >= 0, cum[before % size, k], 0.0)
            # below lag k's first element (row s) the sums only hold earlier rows' diagonals
            out.append((top - low) / (n - s - k))
        return out[0], out[1]

    def _judge_window(self, s: int, n: int):
        """The offline anti-phase test of one window [s, n): (s, n, cycle, band, diag) or None."""
        p = self.p
        lags = int((n - s) / 1.5)
        pa, pb = self._profiles(s, n, lags)
        cycle = first_cycle(pa, self.min_lag, p.path_deg, rise=p.path_deg / 2)
        if cycle is None:
            return None
        lo, hi = int(np.floor(0.4 * cycle)), int(np.ceil(0.6 * cycle))
        half = lo + int(np.argmin(pb[lo:hi + 1]))
        band, diag = pb[half], pb[0]
        if band < p.anti_phase_band_deg and band < diag - p.anti_phase_margin_deg \
                and diag > p.symmetric_deg:
            return (s, n, cycle, float(band), float(diag))
        return None

    def _anti_phase(self, g: int) -> list[LiveEvent]:
        n = g + 1
        s = max(0, n - self.ap_window)
        if n - s < 3 * self.min_lag:
            return []
        mark = self._judge_window(s, n)
        hop_window = n >= self.ap_window and s % self.ap_hop == 0
        items = self.open["anti_phase"]
        out = []
        f = items[0] if items else None
        if mark is not None:
            if f is not None and s <= f.end:
                f.marks = [m for m in f.marks if m[5]] + [mark + (hop_window,)]
                f.end = max(f.end, n)
                self._ap_summary(f)
                out += self._growth(f)
            else:
                if f is not None:
                    out += self._end_anti_phase(f)
                f = _Open("anti_phase", s, n, 0.0, marks=[mark + (hop_window,)])
                self._ap_summary(f)
                items.append(f)
                out.append(self._event("begin", f))
        elif f is not None and s > f.end:        # no window to come can touch it
            out += self._end_anti_phase(f)
        return out

    def _ap_summary(self, f: _Open) -> None:
        marks = f.marks
        f.period = float(np.median([m[2] for m in marks]))
        band = float(np.mean([m[3] for m in marks]))
        diag = float(np.mean([m[4] for m in marks]))
        f.score = 0.5 * limit_score(band, self.p.anti_phase_band_deg) + 0.5 * limit_score(band, diag)

    def _end_anti_phase(self, f: _Open) -> list[LiveEvent]:
        self.open["anti_phase"].remove(f)
        self.ended.append(f)
        return [self._event("end", f)]

    # ---- path repetitions -------------------------------------------------------------
    def _paths(self, g: int, diag_z: np.ndarray, diag_zs: np.ndarray) -> list[LiveEvent]:
        out = []
        for motif, runs, diag in (("path_repetition", self.z_runs, diag_z),
                                  ("reflected_path_repetition", self.zs_runs, diag_zs)):
            open_lags = runs.step(g, diag)
            items = self.open[motif]
            is_open = np.zeros(runs.lags, bool)
            is_open[open_lags] = True
            # a run becomes evidence the frame its second occurrence reaches min_len
            long_now = open_lags[(open_lags >= self.min_lag)
                                 & (g - open_lags - runs.start[open_lags] == self.min_len)]
            for lag in long_now:
                a, b, mean = runs.run_of(int(lag), g)
                out += self._follow(motif, int(lag), a, b, mean, items)
            for f in list(items):
                f.lags = {k for k in f.lags if is_open[k]}
                if not f.lags:
                    items.remove(f)
                    self.ended.append(f)
                    if f.live:
                        out.append(self._event("end", f))
                    continue
                f.end = max(f.end, g - min(f.lags))
                if f.lag in f.lags:
                    _, _, f.mean = runs.run_of(f.lag, g)
                    f.score = limit_score(f.mean, self._limit(motif))
                if motif == "reflected_path_repetition" and f.live and (why := self._explained(f)):
                    f.live = False
                    out.append(self._event("end", f, explained_by=why))
                elif f.live:
                    out += self._growth(f)
        self.ended = [f for f in self.ended if f.end > g - self.ring // 2]
        return out

    # ---- palindromes ----------------------------------------------------------------
    def _palindromes(self, g: int, diag_z: np.ndarray, diag_zs: np.ndarray) -> list[LiveEvent]:
        """A phrase danced backwards (on the other side: anti-phase) right after
        itself: a run along an anti-diagonal from the identity axis outwards,
        reported once the reversed half has lasted the minimum phrase length."""
        out = []
        for motif, runs, diag in (("palindromic_repetition", self.z_anti, diag_z),
                                  ("palindromic_anti_phase", self.zs_anti, diag_zs)):
            grown, done = runs.step(g, diag)
            items = self.open[motif]
            new = []
            for k in grown:
                lo, hi, mean, n = runs.run_of(int(k))
                f = next((f for f in items if int(k) in f.lags), None)
                if f is None and n == self.min_len:
                    new.append((mean / max(1, hi - lo) ** 0.5, int(k), lo, hi, mean))
                elif f is not None and f.lag == int(k):
                    f.start, f.mean = lo, mean
                    f.score = limit_score(mean, self._limit(motif))
                    if f.live and (f.end - f.start) - f.reported >= self.update_every:
                        out.append(self._event("update", f))
            # of the anti-diagonals long enough this frame, the best first (offline
            # keeps the best of one stripe's neighbours)
            for _, k, lo, hi, mean in sorted(new):
                out += self._follow_palindrome(motif, k, lo, hi, mean, items)
            for k in done:
                runs.close(int(k))
                for f in list(items):
                    f.lags.discard(int(k))
                    if not f.lags:
                        items.remove(f)
                        self.ended.append(f)
                        if f.live:
                            out.append(self._event("end", f))
        return out

    def _follow_palindrome(self, motif, k, lo, hi, mean, items) -> list[LiveEvent]:
        """A run just long enough: a neighbouring anti-diagonal of a stripe followed
        already (offline keeps the best of those), or a new palindrome."""
        for f in items:
            if abs(k - f.lag) <= max(3, 0.15 * f.lag) and iou((lo, hi), (f.start, f.end)) > 0.3:
                f.lags.add(k)
                if mean / (hi - lo) ** 0.5 < f.mean / max(1, f.end - f.start) ** 0.5:
                    f.start, f.end, f.lag, f.mean = lo, hi, k, mean
                return []
        f = _Open(motif, lo, hi, limit_score(mean, self._limit(motif)), lag=k, mean=mean, lags={k})
        items.append(f)
        if self._palindrome_explained(f):
            f.live = False                  # offline drops it too: follow it silently
            return []
        return [self._event("begin", f, centre=k / 2.0)]

    def _palindrome_explained(self, f: _Open) -> bool:
        """As offline: a palindrome centred in stillness or inside periodic motion
        it is no longer than 2.5 cycles of, and an anti-phase palindrome where a
        plain one is, or in symmetric motion, is not one of its own."""
        centre = f.lag // 2
        if self._mask(self.still, centre, centre + 1).any():
            return True
        extent = (f.start, f.lag - f.start + 1)
        for q in (self.open["anti_phase"] + self.open["path_repetition"]
                  + [e for e in self.ended if e.motif in ("anti_phase", "path_repetition")]):
            period = q.period or q.lag or 0
            q_end = q.end + (q.lag or 0) if q.motif == "path_repetition" else q.end
            if q.start <= centre < q_end and period and extent[1] - extent[0] <= 2.5 * period:
                return True
        if f.motif == "palindromic_anti_phase":
            if any(iou(extent, (p.start, p.lag - p.start + 1)) > 0.5
                   for p in self.open["palindromic_repetition"]):
                return True
            if self._mostly(self.symmetric_mask, _Open(f.motif, *extent, 0.0)):
                return True
        return False

    def _limit(self, motif: str) -> float:
        return self.p.path_deg if motif in ("path_repetition", "palindromic_repetition") \
            else self.p.reflected_path_deg

    def _follow(self, motif, lag, a, b, mean, items) -> list[LiveEvent]:
        """A run of one lag just long enough: a neighbouring lag of a stripe followed
        already (offline keeps the best of those), the next stretch of the same
        cycle (offline chains them), or a new stripe."""
        for f in items:
            near = abs(lag - f.lag) <= max(3, 0.15 * f.lag) and iou((a, b), (f.start, f.end)) > 0.3
            chained = abs(lag - f.lag) <= 0.2 * max(lag, f.lag) and a <= f.end + 0.5 * f.lag
            if not (near or chained):
                continue
            f.lags.add(lag)
            if near and mean / (b - a) ** 0.5 < f.mean / max(1, f.end - f.start) ** 0.5:
                f.start, f.lag, f.mean = a, lag, mean      # the better lag of one stripe
            f.start = min(f.start, a)
            f.end = max(f.end, b)
            return []
        f = _Open(motif, a, b, limit_score(mean, self._limit(motif)), lag=lag, mean=mean, lags={lag})
        items.append(f)
        if self._mostly(self.still, f) or (motif == "reflected_path_repetition"
                                           and self._explained(f)):
            f.live = False                  # offline drops it too: follow it silently
            return []
        return [self._event("begin", f)]

    def _explained(self, f: _Open) -> str | None:
        """Why a reflected path is no reflection of its own: an anti-phase cycle it
        sits at half of, or a Z path at its lag (symmetric motion), as offline."""
        extent = (f.start, f.end + f.lag)
        for a in self.open["anti_phase"] + [e for e in self.ended if e.motif == "anti_phase"]:
            if a.period and overlap_fraction(extent, (a.start, a.end)) > 0.5:
                if abs((f.lag / a.period) % 1.0 - 0.5) < 0.2:
                    return "anti_phase"
        for q in self.open["path_repetition"]:
            if abs(q.lag - f.lag) <= max(3, 0.15 * f.lag) and iou((f.start, f.end), (q.start, q.end)) > 0.3:
                return "path_repetition"
        if self._mostly(self.symmetric_mask, f):
            return "symmetric"
        return None


def degrees(similarity_row: np.ndarray) -> np.ndarray:
    """A row of Z or Z* as equivalent angles (paper metric), degrees."""
    return equivalent_angle(1.0 - similarity_row, "paper")


__all__ = ["RollingSpectrum", "LiveMotifs", "LiveEvent", "degrees"]
