"""The obvious reference for segmentation: block means, each pose's best match
within a cycle of the other, Foote's kernel cell by cell, local statistics
window by window, the contrast at each peak."""
from __future__ import annotations

import math

import numpy as np


def block_similarity(z_deg, fps):
    n = len(z_deg)
    step = max(1, int(round(fps / 10.0)))
    m = -(-n // step)
    out = np.zeros((m, m))
    for a in range(m):
        for b in range(m):
            cells = [1 - min(max(z_deg[min(i, n - 1)][min(j, n - 1)], 0), 90) / 90
                     for i in range(a * step, a * step + step) for j in range(b * step, b * step + step)]
            out[a, b] = sum(cells) / len(cells)
    return out, step


def phase_free(sim, reach):
    m = len(sim)
    best = [[max(sim[i][k] for k in range(max(0, j - reach), min(m, j + reach + 1)))
             for j in range(m)] for i in range(m)]
    return [[(best[i][j] + best[j][i]) / 2 for j in range(m)] for i in range(m)]


def novelty(sim, half):
    m = len(sim)
    out = []
    for t in range(m):
        within = [0.0, 0.0]
        across = [0.0, 0.0]
        for u in range(2 * half):
            for v in range(2 * half):
                i, j = t - half + u, t - half + v
                if not (0 <= i < m and 0 <= j < m):
                    continue
                x, y = u - half + 0.5, v - half + 0.5
                w = math.exp(-0.5 * (x / (0.5 * half)) ** 2) * math.exp(-0.5 * (y / (0.5 * half)) ** 2)
                side = within if (x > 0) == (y > 0) else across
                side[0] += w * sim[i][j]
                side[1] += w
        out.append(max(0.0, within[0] / within[1] - across[0] / across[1])
                   if within[1] and across[1] else 0.0)
    return np.array(out)


def segment(z_deg, fps, kernels_s=(3.0, 6.0, 12.0), min_gap_s=3.0, context_s=20.0,
            threshold=1.0, edge_s=1.0, cycle_s=1.5, min_contrast_deg=8.0):
    sim, step = block_similarity(z_deg, fps)
    rate = fps / step
    sim = phase_free(sim.tolist(), int(round(cycle_s * rate / 2)))
    curves, raw = [], []
    for width in kernels_s:
        c = novelty(sim, max(2, int(round(width * rate / 2))))
        raw.append(c)
        curves.append(c / (np.median(np.abs(c - np.median(c))) + 1e-9))
    curve = np.mean(curves, axis=0)
    contrast = np.mean(raw, axis=0)
    m = curve.size
    gap, edge = max(1, round(min_gap_s * rate)), round(edge_s * rate)
    context = max(gap, round(context_s * rate / 2))
    n = len(z_deg)
    cuts = []
    for t in range(edge, m - edge):
        near = curve[max(0, t - gap):t + gap + 1]
        if curve[t] < near.max() or any(curve[k] == curve[t] for k in range(max(0, t - gap), t)):
            continue
        local = curve[max(0, t - context):t + context + 1]
        centre = np.median(local)
        if (curve[t] > centre + threshold * (np.median(np.abs(local - centre)) + 1e-9) and curve[t] > 0
                and contrast[t] * 90 >= min_contrast_deg):
            cuts.append(min(n - 1, t * step + step // 2))
    bounds = [0] + cuts + [n]
    return [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
