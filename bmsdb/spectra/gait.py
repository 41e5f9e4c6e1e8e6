"""Rapidity, stillness and the gait cycle read from the spectra (pure array code).

Rapidity is the paper's eq. 17, the distance from one frame to the next times the
frame rate. Periodic motion shows in Z's lag profile as a peak at the cycle (the
stride T of a walk: the same leg forward again) and, for anti-phase motion, in
Z*'s lag profile as a peak at half the cycle (the other leg forward, i.e. the
mirror image of the pose T/2 earlier).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .matrices import lag_profiles
from .metrics import check_states, equivalent_angle, frame_distances

#: Stillness defaults: below this rapidity (degrees per second, after smoothing) ...
STILL_DEG_PER_S = 15.0
#: ... for at least this long (seconds) ...
STILL_MIN_S = 0.5
#: ... with the rapidity first averaged over this window (seconds), since
#: frame-to-frame marker jitter alone reads 5-15 °/s at 120 fps.
STILL_SMOOTHING_S = 0.1
RAPIDITY_UNITS = ("deg/s", "D/s")


def rapidity(q, fps: float, *, metric: str = "paper", weights=None,
             unit: str = "D/s") -> np.ndarray:
    """Rapidity per frame (paper eq. 17): (N, J, 4) -> (N,).

    ``unit="D/s"`` (default): ``D(Ψ(tᵢ), Ψ(tᵢ₋₁))·fps``, exactly as the paper
    writes it; ``unit="deg/s"``: the same step as its equivalent angle, ``θ(D)·fps``
    degrees per second, the unit of stillness thresholds. Frame 0 has no
    predecessor and repeats frame 1's value (0 for a single frame).
    """
    if unit not in RAPIDITY_UNITS:
        raise ParameterError(f"unknown rapidity unit {unit!r}; choose one of "
                             f"{', '.join(RAPIDITY_UNITS)}")
    fps = _check_fps(fps)
    q = check_states(q)
    if q.shape[0] < 2:
        return np.zeros(q.shape[0])
    step = frame_distances(q[1:], q[:-1], metric=metric, weights=weights)
    if unit == "deg/s":
        step = equivalent_angle(step, metric)
    return np.concatenate([step[:1], step]) * fps


def _check_fps(fps) -> float:
    if not (np.isfinite(fps) and fps > 0):
        raise ParameterError(f"frame rate must be a positive number, got {fps!r}")
    return float(fps)


def _moving_average(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1:
        return x
    pad = width // 2
    padded = np.pad(x, (pad, width - 1 - pad), mode="edge")
    c = np.concatenate([[0.0], np.cumsum(padded)])
    return (c[width:] - c[:-width]) / width


def stillness_intervals(q, fps: float, *, metric: str = "paper", weights=None,
                        threshold: float = STILL_DEG_PER_S, min_duration: float = STILL_MIN_S,
                        smoothing: float = STILL_SMOOTHING_S) -> np.ndarray:
    """Stretches of stillness: the rapidity in degrees per second (see
    :func:`rapidity`), averaged over ``smoothing`` seconds, stays below
    ``threshold`` for at least ``min_duration`` seconds. (N, J, 4) -> (K, 2) int
    frame intervals [start, stop), in order. Defaults: 15 °/s, 0.5 s, 0.1 s."""
    fps = _check_fps(fps)
    for name, value in (("threshold", threshold), ("min_duration", min_duration),
                        ("smoothing", smoothing)):
        if not (np.isfinite(value) and value >= 0):
            raise ParameterError(f"{name} must be a non-negative number, got {value!r}")
    r = rapidity(q, fps, metric=metric, weights=weights, unit="deg/s")
    smooth = _moving_average(r, int(round(smoothing * fps)))
    still = np.concatenate([[False], smooth < threshold, [False]])
    edges = np.flatnonzero(np.diff(still.astype(np.int8)))
    intervals = edges.reshape(-1, 2)
    keep = (intervals[:, 1] - intervals[:, 0]) >= max(1, int(np.ceil(min_duration * fps)))
    return intervals[keep]


# ---- peaks of lag profiles ---------------------------------------------------------

def _refine(profile: np.ndarray, k: int) -> float:
    """Sub-frame position of a peak by the parabola through its neighbours."""
    if 0 < k < profile.size - 1:
        left, mid, right = profile[k - 1], profile[k], profile[k + 1]
        curvature = left - 2.0 * mid + right
        if curvature < 0:
            return k + 0.5 * (left - right) / curvature
    return float(k)


def _interior_maxima(profile: np.ndarray, lo: int, hi: int) -> np.ndarray:
    k = np.arange(max(lo, 1), min(hi, profile.size - 1))
    if k.size == 0:
        return k
    is_peak = (profile[k] >= profile[k - 1]) & (profile[k] > profile[k + 1])
    return k[is_peak]


def stride_period(z_profile, *, min_lag: int = 1) -> float | None:
    """The cycle of periodic motion from Z's lag profile, in frames (sub-frame).

    The central peak at lag 0 is skipped up to the profile's first minimum; the
    cycle is then the highest local maximum. None when there is none (the motion
    does not repeat within the profile). (L,) -> float | None.
    """
    p = np.asarray(z_profile, dtype=np.float64)
    if p.ndim != 1:
        raise ParameterError(f"a lag profile is one value per lag, got shape {p.shape}")
    rising = np.flatnonzero(np.diff(p) > 0)  # the central peak ends where p first rises
    if rising.size == 0:
        return None
    peaks = _interior_maxima(p, max(min_lag, int(rising[0])), p.size)
    if peaks.size == 0:
        return None
    return float(_refine(p, int(peaks[np.argmax(p[peaks])])))


def strongest_band(profile, *, min_lag: int = 1, max_lag: int | None = None) -> float | None:
    """The lag (frames, sub-frame) of the strongest off-axis band: the highest
    local maximum of a lag profile at lags in [min_lag, max_lag]. For Z* of a walk
    it lies at half the stride. None when the profile has no interior peak there."""
    p = np.asarray(profile, dtype=np.float64)
    if p.ndim != 1:
        raise ParameterError(f"a lag profile is one value per lag, got shape {p.shape}")
    hi = p.size if max_lag is None else min(p.size, int(max_lag) + 1)
    peaks = _interior_maxima(p, min_lag, hi)
    if peaks.size == 0:
        return None
    return float(_refine(p, int(peaks[np.argmax(p[peaks])])))


@dataclass(frozen=True)
class GaitCycle:
    """The cycle of a periodic clip, read from its lag profiles.

    ``stride`` (frames) and ``stride_s`` (seconds): Z's cycle; ``mirror_lag`` and
    ``mirror_lag_s``: Z*'s strongest band; ``mirror_ratio`` = mirror_lag / stride
    (≈ 0.5 for anti-phase motion such as walking). Each is None when not found.
    """

    fps: float
    stride: float | None
    mirror_lag: float | None
    profiles: object  # LagProfiles

    @property
    def stride_s(self) -> float | None:
        return None if self.stride is None else self.stride / self.fps

    @property
    def mirror_lag_s(self) -> float | None:
        return None if self.mirror_lag is None else self.mirror_lag / self.fps

    @property
    def mirror_ratio(self) -> float | None:
        if self.stride is None or self.mirror_lag is None:
            return None
        return self.mirror_lag / self.stride

    def to_dict(self) -> dict:
        def plain(x):
            return None if x is None else float(x)
        return {"fps": self.fps, "stride_frames": plain(self.stride),
                "stride_s": plain(self.stride_s), "mirror_lag_frames": plain(self.mirror_lag),
                "mirror_lag_s": plain(self.mirror_lag_s), "mirror_ratio": plain(self.mirror_ratio)}


def gait_cycle(q, fps: float, *, twins, metric: str = "paper", weights=None,
               max_lag: int | None = None) -> GaitCycle:
    """Stride and Z*'s band of a state sequence: (N, J, 4) -> GaitCycle.
    ``max_lag`` (frames) bounds the search; default N // 2."""
    fps = _check_fps(fps)
    profiles = lag_profiles(q, twins=twins, metric=metric, weights=weights, max_lag=max_lag)
    return GaitCycle(fps, stride_period(profiles.z), strongest_band(profiles.zs), profiles)
