"""The obvious reference for phrase queries: every path in every clip, one by one."""
from __future__ import annotations

import numpy as np

from bmsdb.query import Hit, band_windows, path_offsets
from bmsdb.spectra.metrics import distance_from_angle
from bmsdb.motifs import analysis_frames
from bmsdb.poses import read_footing


def paper_distance(a, b):
    """Mean over joints of 1 − |a·b|, written out. a, b: (J, 4)."""
    return float(np.mean([1.0 - abs(float(np.dot(x, y))) for x, y in zip(a, b)]))


def distance_table(samples, frames):
    """paper_distance of every sample against every frame, by broadcasting (the
    pair by pair loop was most of test_query's minutes). samples (M, J, 4),
    frames (F, J, 4) -> (M, F)."""
    dots = np.sum(samples[:, None] * frames[None, :], axis=-1)     # (M, F, J)
    return np.mean(1.0 - np.abs(dots), axis=-1)


def brute_force_hits(phrase, index):
    """Samples and stored rows read with the phrase's footing (the reading itself is
    checked against its own reference, tests/naive_local_poses.py), float32 rows as
    the index keeps them."""
    limit = np.inf if phrase.max_deg is None else float(distance_from_angle(phrase.max_deg))
    samples = read_footing(phrase.samples, phrase.footing)
    found = []
    for clip_id, entry in index.entries.items():
        states = read_footing(index.clip_states(clip_id), phrase.footing).astype(np.float64)
        idx = analysis_frames(entry.frames, entry.fps, 30.0)
        table = distance_table(samples, states)     # every sample against every frame, once
        paths = band_paths if phrase.variant == "band" else uniform_paths
        for t0, first, last, tempo, mean in paths(phrase, table):
            if mean <= limit:
                found.append(Hit(clip_id, entry.name, int(idx[first]),
                                 int(idx[min(last, idx.size - 1)]) + 1, mean, tempo,
                                 phrase.reflected, phrase.reversed))
    found.sort(key=lambda h: (round(h.distance, 12), h.clip_id, h.start, h.tempo))
    kept = []
    for h in found:
        own = phrase.own_frames
        if phrase.own_clip == h.clip_id and own and h.start < own[1] and own[0] < h.end:
            continue
        if any(k.clip_id == h.clip_id and same_repeat(phrase, index.entries[h.clip_id].fps, h, k)
               for k in kept):
            continue
        kept.append(h)
        if len(kept) == phrase.top:
            break
    return kept


def uniform_paths(phrase, table):
    """(t0, first row, last row, tempo, mean distance) of every path at each tempo."""
    pos = path_offsets(phrase)
    for t, tempo in enumerate(phrase.tempos):
        span = int(pos[t].max())
        for t0 in range(table.shape[1] - span):
            mean = float(np.mean([table[m, t0 + pos[t, m]] for m in range(pos.shape[1])]))
            yield t0, t0, t0 + span, tempo, mean


def band_paths(phrase, table):
    """The band variant: each sample takes the best frame of its band (first of equals)."""
    lo, hi = band_windows(phrase)
    span = int(hi.max())
    length = phrase.offsets[-1] * 30.0
    for t0 in range(table.shape[1] - span):
        chosen, values = [], []
        for m in range(lo.size):
            window = [table[m, t0 + p] for p in range(lo[m], hi[m] + 1)]
            k = int(np.argmin(window))
            chosen.append(lo[m] + k)
            values.append(window[k])
        first, last = min(chosen), max(chosen)
        yield t0, t0 + first, t0 + last, length / max(last - first, 1), float(np.mean(values))


def same_repeat(phrase, fps, a, b):
    """Hits that overlap, or (with spacing) start less than spacing·duration apart."""
    if phrase.spacing is None:
        return a.start < b.end and b.start < a.end
    return abs(a.start - b.start) < phrase.spacing * phrase.duration * fps
