"""The obvious reference for phrase queries: every path in every clip, one by one."""
from __future__ import annotations

import numpy as np

from bmsdb.query import Hit, path_offsets
from bmsdb.spectra.metrics import distance_from_angle
from bmsdb.motifs import analysis_frames


def paper_distance(a, b):
    """Mean over joints of 1 − |a·b|, written out. a, b: (J, 4)."""
    return float(np.mean([1.0 - abs(float(np.dot(x, y))) for x, y in zip(a, b)]))


def brute_force_hits(phrase, index):
    limit = float(distance_from_angle(phrase.max_deg))
    pos = path_offsets(phrase)
    found = []
    for clip_id, entry in index.entries.items():
        states = index.clip_states(clip_id).astype(np.float64)
        idx = analysis_frames(entry.frames, entry.fps, 30.0)
        # every sample against every frame, once
        table = np.array([[paper_distance(s, f) for f in states] for s in phrase.samples])
        for t, tempo in enumerate(phrase.tempos):
            span = int(pos[t].max())
            for t0 in range(states.shape[0] - span):
                mean = float(np.mean([table[m, t0 + pos[t, m]] for m in range(pos.shape[1])]))
                if mean <= limit:
                    found.append(Hit(clip_id, entry.name, int(idx[t0]),
                                     int(idx[min(t0 + span, idx.size - 1)]) + 1, mean, tempo,
                                     phrase.reflected, phrase.reversed))
    found.sort(key=lambda h: (h.distance, h.clip_id, h.start, h.tempo))
    kept = []
    for h in found:
        own = phrase.own_frames
        if phrase.own_clip == h.clip_id and own and h.start < own[1] and own[0] < h.end:
            continue
        if any(k.clip_id == h.clip_id and h.start < k.end and k.start < h.end for k in kept):
            continue
        kept.append(h)
        if len(kept) == phrase.top:
            break
    return kept
