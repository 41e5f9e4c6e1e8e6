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
    """[(i, j, span, code, tempo, distance)] for one ordered pair of clips: every
    window of a against every start of b, every relation and tempo."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    sims = {False: naive_similarity(a, b), True: naive_similarity(mirror_states(a, twins), b)}
    moving = naive_moving(a, window, limit)
    nb = b.shape[0]
    out = []
    for i in range(a.shape[0] - window + 1):
        if not moving[i]:
            continue
        best = np.full(nb, np.inf)
        best_code = np.full(nb, -1)
        best_tempo = np.zeros(nb)
        best_span = np.zeros(nb, int)
        for code in range(4):
            if code not in codes:
                continue
            mirrored, reversed_ = bool(code & 2), bool(code & 1)
            for tempo in tempos:
                fwd = np.array([int(np.rint(m / tempo)) for m in range(window)])
                span = int(fwd[-1])
                offsets = span - fwd if reversed_ else fwd
                j = np.arange(max(nb - span, 0))
                d = 1.0 - sims[mirrored][i + np.arange(window)[None, :],
                                         j[:, None] + offsets[None, :]].mean(axis=1)
                if same:   # a place in the window's own clip may not overlap it
                    d[(j <= i + window - 1) & (i <= j + span)] = np.inf
                better = d < best[j] - 1e-12
                jb = j[better]
                best[jb], best_code[jb], best_tempo[jb], best_span[jb] = d[better], code, tempo, span
        found = sorted((best[j], j) for j in range(nb) if best_code[j] >= 0 and best[j] <= limit)
        kept = []
        for d, j in found:
            if all(j > kj + best_span[kj] or kj > j + best_span[j] for kj in kept):
                kept.append(j)
        out += [(i, j, int(best_span[j]), int(best_code[j]), float(best_tempo[j]), float(best[j]))
                for j in kept]
    return out


def naive_match_table(states: dict, twins, window, tempos, codes, limit):
    """Every ordered pair of clips of an archive, as a MatchTable."""
    from bmsdb.families import MatchTable
    rows = []
    for a in states:
        for b in states:
            rows += [(a, i, b, j, span, code, tempo, d) for i, j, span, code, tempo, d in
                     naive_pair_matches(states[a], states[b], twins, window, tempos, codes, limit,
                                        a == b)]
    if not rows:
        return MatchTable.empty()
    cols = list(zip(*rows))
    ints = [np.array(c, np.int64) for c in cols[:6]]
    return MatchTable(*ints, np.array(cols[6], float), np.array(cols[7], float)).sorted()
