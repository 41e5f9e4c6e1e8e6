"""The slow, obvious discovery: every window of every clip against every start of
every clip, for every relation and tempo, on the exact paper metric; then the
families formed by the same rules written out plainly (bmsdb.recurrence and
bmsdb.families say what the rules are)."""
from __future__ import annotations

import numpy as np

from bmsdb.kinematics import mirror_states


def naive_similarity(a, b):
    """Paper similarity of every row of a (N, J, 4) with every row of b (M, J, 4)."""
    return np.abs(np.einsum("njc,mjc->nmj", a, b)).mean(axis=2)


def naive_moving(states, window, limit):
    out = []
    for i in range(states.shape[0] - window + 1):
        mid = states[i + window // 2]
        d = [1.0 - np.abs((states[i + m] * mid).sum(axis=1)).mean() for m in range(window)]
        out.append(np.mean(d) > limit)
    return np.array(out, bool)


def naive_pair_matches(a, b, twins, window, tempos, codes, limit, same):
    """[(i, j, span, code, tempo, distance)] for one ordered pair of clips."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    sims = {False: naive_similarity(a, b), True: naive_similarity(mirror_states(a, twins), b)}
    moving = naive_moving(a, window, limit)
    out = []
    for i in range(a.shape[0] - window + 1):
        if not moving[i]:
            continue
        found = []
        for j in range(b.shape[0]):
            best = None
            for code in range(4):
                if code not in codes:
                    continue
                mirrored, reversed_ = bool(code & 2), bool(code & 1)
                for t, tempo in enumerate(tempos):
                    fwd = [int(np.rint(m / tempo)) for m in range(window)]
                    span = fwd[-1]
                    if j + span >= b.shape[0]:
                        continue
                    if same and j <= i + window - 1 and i <= j + span:
                        continue
                    rows = [j + (span - p if reversed_ else p) for p in fwd]
                    d = 1.0 - np.mean([sims[mirrored][i + m, rows[m]] for m in range(window)])
                    if best is None or d < best[0] - 1e-12:
                        best = (d, code, tempo, span)
            if best is not None and best[0] <= limit:
                found.append((best[0], j, best[1], best[2], best[3]))
        found.sort()
        kept = []
        for d, j, code, tempo, span in found:
            if all(j > kj + ks or kj > j + span for _, kj, _, _, ks in kept):
                kept.append((d, j, code, tempo, span))
        out += [(i, j, span, code, tempo, d) for d, j, code, tempo, span in kept]
    return out
