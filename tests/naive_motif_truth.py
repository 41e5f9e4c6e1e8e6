"""The obvious reference for what a labelled bout's spectrum shows (issue 18).

For one bout: Z and Z* from ``clip.states("paper")`` and
:func:`bmsdb.spectra.bilateral_spectra` at about 30 Hz, then their lag profiles
written out cell by cell (mean of Z[i, i + lag] over i): first the median
profile of 3 s windows every 0.5 s (short cycles, tempo drifting over the bout),
and when that shows no cycle, the profile of the whole bout (cycles of several
seconds: twists, knee raises, toe touches). On the first that shows a cycle:

* symmetric: the median of Z*'s diagonal is under ``symmetric_deg`` (each moment
  close to its own mirror image);
* the cycle T: Z's first strong off-zero similarity peak, i.e. the first local
  minimum of the angle profile past ``min_lag_s`` that Z has risen at least
  ``RISE_DEG`` to before it and that is under ``CYCLE_DEG``;
* anti-phase: a cycle, no symmetry, and Z*'s profile has its best (lowest)
  angle within 0.4-0.6 T at least ``MARGIN_DEG`` under Z's profile there and
  under Z*'s own diagonal (the mirrored pose comes back at half the cycle; the
  pose itself does not);
* strong: the anti-phase contrast (Z minus Z* at the half cycle) is at least
  ``STRONG_DEG``; then the anti-phase explains the path repetition at T and the
  bout is not expected to report it separately; a weak band (gait) keeps both;
* path repetition: a cycle that no strong anti-phase explains.

Deliberately slow and plain; shares no code with bmsdb.motifs.
"""
from __future__ import annotations

import numpy as np

RATE = 30.0
SYMMETRIC_DEG = 15.0
CYCLE_DEG = 20.0       # the whole-bout profile is an average over a natural bout
RISE_DEG = 5.0
MARGIN_DEG = 1.0
STRONG_DEG = 6.0
MIN_LAG_S = 0.4
MIN_OVERLAP_S = 1.0    # lags up to the bout's length minus this
SHORT_WINDOW_S = 3.0


def bout_spectra(clip, start, end):
    """Z and Z* angles (degrees) of clip frames [start, end) at about RATE."""
    from bmsdb.kinematics import mirror_permutation
    from bmsdb.spectra import bilateral_spectra, equivalent_angle
    q, names = clip.states("paper")
    step = max(1, int(round(clip.fps / RATE)))
    frames = list(range(start, end, step))
    z, zs = bilateral_spectra(q[frames], twins=mirror_permutation(clip.skeleton, names))
    return equivalent_angle(1 - np.asarray(z, float)), equivalent_angle(1 - np.asarray(zs, float))


def lag_profile(angle, max_lag):
    n = len(angle)
    out = []
    for lag in range(max_lag + 1):
        cells = [angle[i][i + lag] for i in range(n - lag)]
        out.append(sum(cells) / len(cells))
    return out


def median_profile(angle, window, hop, max_lag):
    n = len(angle)
    profiles = []
    for s in range(0, n - window + 1, hop):
        part = [row[s:s + window] for row in angle[s:s + window]]
        profiles.append(lag_profile(part, max_lag))
    return [float(np.median([p[lag] for p in profiles])) for lag in range(max_lag + 1)]


def first_cycle(profile, min_lag):
    for lag in range(min_lag, len(profile) - 1):
        low = profile[lag] <= profile[lag - 1] and profile[lag] <= profile[lag + 1]
        if low and profile[lag] < CYCLE_DEG and max(profile[:lag]) - profile[lag] >= RISE_DEG:
            return lag
    return None


def bout_truth(z_deg, zs_deg, fps=RATE) -> dict:
    """What the bout's spectra show. -> {"motifs": set, "cycle_s", "diag", "band",
    "z_at_half", "contrast"} (angles in degrees)."""
    n = len(z_deg)
    diag = float(np.median([zs_deg[i][i] for i in range(n)]))
    window = int(SHORT_WINDOW_S * fps)
    scales = [(window, int(window / 1.5))] if n > window else []
    scales.append((n, max(1, n - int(MIN_OVERLAP_S * fps))))
    for window, max_lag in scales:
        pz = median_profile(z_deg, window, int(0.5 * fps), max_lag)
        ps = median_profile(zs_deg, window, int(0.5 * fps), max_lag)
        cycle = first_cycle(pz, int(MIN_LAG_S * fps))
        if cycle is not None:
            break
    out = {"motifs": set(), "cycle_s": None, "diag": diag, "band": None, "z_at_half": None,
           "contrast": None}
    if diag < SYMMETRIC_DEG:
        out["motifs"].add("symmetric")
    if cycle is None:
        return out
    out["cycle_s"] = cycle / fps
    half = min(range(int(0.4 * cycle), int(np.ceil(0.6 * cycle)) + 1), key=lambda lag: ps[lag])
    band, z_half = ps[half], pz[half]
    out.update(band=band, z_at_half=z_half, contrast=z_half - band)
    anti = diag >= SYMMETRIC_DEG and band < z_half - MARGIN_DEG and band < ps[0] - MARGIN_DEG
    if anti:
        out["motifs"].add("anti_phase")
    if not (anti and z_half - band >= STRONG_DEG):
        out["motifs"].add("path_repetition")
    return out
