"""The labelled motif benchmark: real CMU clips composed so the truth is exact.

    .venv/bin/python bench/motif_truth.py [--cmu ../shared/mocap/cmu] [-o bench/out/motif-bench]

Writes one AMC per item (with its subject's ASF beside it) and ``truth.json``.
The items, each built at the level of AMC channels from real phrases P (1.5–2 s
of dance or kata that, screened below, holds no motif of its own):

* P + mirror(P)                 -> reflected_path_repetition
* P + reverse(P)                -> palindromic_repetition
* P + mirror(reverse(P))        -> palindromic_anti_phase
* P + P                         -> path_repetition
* P₁ + hold(last pose, 1 s) + P₂ -> stillness (P₁P₂ one continuous phrase)
* X[..k] + Y + X[k..]           -> state_repetition (pose k returns once)
* X[..k] + Y + mirror(X[k..])   -> reflected_state_repetition
* P alone, Y alone              -> negatives: nothing to find
* the real level walks          -> anti_phase and path_repetition
* the jumping-jack stretches of 13_29–13_31 -> symmetric (see JACKS_UNSCORED)

A phrase is screened with a plain spectrum written out here (independent of
bmsdb.spectra): no joint jumps over 20° between frames (capture glitches), every
pair of its poses at least 0.25 s apart differs by ≥ 10° (no repeat, no
palindrome), no pose is within 12° of any mirrored pose and none within 20° of its
own mirror (no reflection, no symmetry), and within every quarter second it moves
by 8° or more (never still, not even at its ends).

Jumping-jack ranges are fixed from forward kinematics, not from the spectra: a
jack is a moment when both hands are above the head; moments less than 1.5
cycles apart belong to one bout, and a bout runs from half a cycle before its
first jack to half a cycle after its last.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import bmsdb  # noqa: E402
from bmsdb.compose import concatenate, hold  # noqa: E402

LEVEL_WALKS = ("02_01", "02_02", "05_01", "07_01", "07_02", "07_04", "07_05")
JUMPING_JACK_TAKES = ("13_29", "13_30", "13_31")
#: A jumping jack repeats only loosely (9–23° between cycles in these takes) and
#: each up-and-down is time-symmetric, so whether path, palindrome or state
#: repetitions show depends on the subject's consistency, not on construction:
#: on these items only the rest are scored.
JACKS_UNSCORED = ("path_repetition", "palindromic_repetition", "state_repetition",
                  "palindromic_anti_phase")
PHRASE_SOURCES = ("05_02", "05_03", "05_06", "05_10", "05_11", "135_06", "131_04", "18_15",
                  "55_02", "55_12", "55_25", "55_27", "60_01", "60_10", "61_01", "61_10", "49_08")


# ---- a plain spectrum for screening ----------------------------------------------
def plain_angles(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Equivalent angle (deg) of the paper metric, joints weighted equally.
    a: (N, J, 4), b: (M, J, 4) -> (N, M)."""
    dots = np.abs(np.einsum("ijk,ljk->ilj", a, b))
    d = 1.0 - np.clip(dots, 0, 1).mean(axis=-1)
    return np.degrees(2 * np.arccos(np.clip(1 - d, -1, 1)))


def screened(clip: bmsdb.Clip, start: int, stop: int, step: int = 2) -> bool:
    part = clip.slice(start, stop)
    q, _ = part.states()
    qs, _ = part.mirrored_states()
    jumps = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], -1)), 0, 1)))
    if jumps.max() > 20:
        return False
    a, b = q[::step], qs[::step]
    z, zs = plain_angles(a, a), plain_angles(a, b)
    near = int(0.25 * clip.fps / step)
    if z[np.triu(np.ones_like(z, bool), near)].min() < 10:
        return False        # a pose returns: a repeat or palindrome of its own
    if zs.min() < 12 or np.diagonal(zs).min() < 20:
        return False        # a pose is (nearly) the mirror of another, or symmetric
    # never still: within every quarter second the pose moves by 8 degrees or more
    moves = [z[i, max(0, i - near):i + near + 1].max() for i in range(z.shape[0])]
    return bool(min(moves) >= 8)


def find_phrases(clip: bmsdb.Clip, length_s: float, count: int, rng) -> list[int]:
    """Start frames of up to ``count`` screened, non-overlapping phrases."""
    length = int(length_s * clip.fps)
    starts = list(range(0, clip.frames - length, int(0.25 * clip.fps)))
    rng.shuffle(starts)
    chosen: list[int] = []
    for s in starts:
        if len(chosen) == count:
            break
        if any(abs(s - c) < 2 * length for c in chosen):
            continue
        if screened(clip, s, s + length):
            chosen.append(s)
    return sorted(chosen)


def distinct(clip, a: tuple[int, int], b: tuple[int, int], step: int = 4) -> bool:
    """Y must differ from X, plainly and mirrored, by >= 12 degrees everywhere."""
    qa, _ = clip.slice(*a).states()
    qb, _ = clip.slice(*b).states()
    qbs, _ = clip.slice(*b).mirrored_states()
    return (plain_angles(qa[::step], qb[::step]).min() >= 12
            and plain_angles(qa[::step], qbs[::step]).min() >= 12)


# ---- items ------------------------------------------------------------------------
def motif(name, start, end, partner=None):
    return {"motif": name, "start": int(start), "end": int(end),
            "partner_start": None if partner is None else int(partner[0]),
            "partner_end": None if partner is None else int(partner[1])}


def phrase_items(clip: bmsdb.Clip, tag: str, rng) -> list[tuple[str, bmsdb.Clip, list, str]]:
    subject, trial = clip.name.split("_")[:2]
    items = []
    length_s = float(rng.uniform(1.5, 2.0))
    length = int(length_s * clip.fps)
    for k, s in enumerate(find_phrases(clip, length_s, 3, rng)):
        p = clip.slice(s, s + length)
        n = p.frames
        src = f"{clip.name}[{s}:{s + length}]"
        base = f"{subject}_{trial}{tag}{k}"
        items += [
            (f"{base}_mirror", concatenate([p, p.mirrored()]),
             [motif("reflected_path_repetition", 0, n, (n, 2 * n))], f"P + mirror(P), P = {src}"),
            (f"{base}_reverse", concatenate([p, p.reversed()]),
             [motif("palindromic_repetition", 0, n, (n, 2 * n))], f"P + reverse(P), P = {src}"),
            (f"{base}_mirrev", concatenate([p, p.reversed().mirrored()]),
             [motif("palindromic_anti_phase", 0, n, (n, 2 * n))],
             f"P + mirror(reverse(P)), P = {src}"),
            (f"{base}_repeat", concatenate([p, p]),
             [motif("path_repetition", 0, n, (n, 2 * n))], f"P + P, P = {src}"),
            (f"{base}_single", p, [], f"P alone (negative), P = {src}"),
        ]
        half = n // 2
        held = int(clip.fps)
        items.append((f"{base}_hold",
                      concatenate([clip.slice(s, s + half), hold(clip, s + half - 1, held),
                                   clip.slice(s + half, s + length)]),
                      [motif("stillness", half, half + held)],
                      f"P1 + hold(1 s) + P2, P1P2 = {src}"))
        # state repetition: pose s+half returns after a different phrase Y
        y = _filler(clip, (s, s + length), int(1.0 * clip.fps), rng)
        if y is None:
            continue
        before = clip.slice(s, s + half + 1)
        after = clip.slice(s + half, s + length)
        filler = clip.slice(*y)
        w = int(0.1 * clip.fps)
        j = before.frames + filler.frames
        state = [motif("state_repetition", half - w, half + w + 1, (j - w, j + w + 1))]
        reflected = [motif("reflected_state_repetition", half - w, half + w + 1, (j - w, j + w + 1))]
        items.append((f"{base}_state", concatenate([before, filler, after]), state,
                      f"X[..k] + Y + X[k..], X = {src}, k = {s + half}, Y = {clip.name}{list(y)}"))
        items.append((f"{base}_rstate", concatenate([before, filler, after.mirrored()]), reflected,
                      f"X[..k] + Y + mirror(X[k..]), X = {src}, k = {s + half}, "
                      f"Y = {clip.name}{list(y)}"))
        items.append((f"{base}_filler", filler, [], f"Y alone (negative), Y = {clip.name}{list(y)}"))
    return items


def _filler(clip, x: tuple[int, int], length: int, rng):
    starts = list(range(0, clip.frames - length, int(0.25 * clip.fps)))
    rng.shuffle(starts)
    for s in starts:
        if s + length > x[0] - clip.fps and s < x[1] + clip.fps:
            continue
        if screened(clip, s, s + length) and distinct(clip, x, (s, s + length)):
            return (s, s + length)
    return None


def jumping_jack_bouts(clip: bmsdb.Clip) -> list[tuple[int, int]]:
    """Bouts of jumping jacks from forward kinematics (see the module docstring)."""
    index = {n: k for k, n in enumerate(clip.joint_names)}
    pos = clip.positions
    up = np.minimum(pos[:, index["lhand"], 1], pos[:, index["rhand"], 1]) - pos[:, index["head"], 1]
    edges = np.flatnonzero(np.diff(np.concatenate([[0], (up > 0).astype(int), [0]])))
    jacks = [(a + b) // 2 for a, b in zip(edges[::2], edges[1::2]) if b - a > 5]
    if len(jacks) < 2:
        return []
    cycle = float(np.median(np.diff(jacks)))
    bouts, group = [], [jacks[0]]
    for j in jacks[1:]:
        if j - group[-1] <= 1.5 * cycle:
            group.append(j)
        else:
            bouts.append(group)
            group = [j]
    bouts.append(group)
    return [(max(0, int(g[0] - cycle / 2)), min(clip.frames, int(g[-1] + cycle / 2)))
            for g in bouts if len(g) >= 2]


def build(cmu: Path, out: Path, seed: int = 7, sources=PHRASE_SOURCES) -> dict:
    """Write the benchmark into ``out``; returns the truth document."""
    rng = np.random.default_rng(seed)
    out.mkdir(parents=True, exist_ok=True)
    sheet = bmsdb.read_metadata_sheet(cmu / "cmu-mocap-index.tsv") if (cmu / "cmu-mocap-index.tsv").exists() else {}
    entries = []

    def write(name, clip, truth, recipe, asf, unscored=()):
        clip.write_amc(out / f"{name}.amc")
        target = out / asf.name
        if not target.exists():
            shutil.copyfile(asf, target)
        entries.append({"clip": name, "frames": clip.frames, "fps": clip.fps, "recipe": recipe,
                        "truth": truth, "unscored": list(unscored)})

    for name in sources:
        amc = cmu / f"{name}.amc"
        if not amc.exists():
            continue
        clip = bmsdb.read_clip(amc, meta=sheet)
        for item, composed, truth, recipe in phrase_items(clip, "p", rng):
            write(item, composed, truth, recipe, bmsdb.find_asf(amc))
    for name in LEVEL_WALKS:
        amc = cmu / f"{name}.amc"
        if amc.exists():
            clip = bmsdb.read_clip(amc, meta=sheet)
            n = clip.frames
            write(f"{name.split('_')[0]}_walk{name.split('_')[1]}", clip,
                  [motif("anti_phase", 0, n), motif("path_repetition", 0, n)],
                  f"real level walk {name}", bmsdb.find_asf(amc))
    for name in JUMPING_JACK_TAKES:
        amc = cmu / f"{name}.amc"
        if not amc.exists():
            continue
        clip = bmsdb.read_clip(amc, meta=sheet)
        for k, (a, b) in enumerate(jumping_jack_bouts(clip)):
            part = clip.slice(a, b)
            n = part.frames
            write(f"13_jacks{name.split('_')[1]}{k}", part, [motif("symmetric", 0, n)],
                  f"jumping jacks {name}[{a}:{b}] (hands above head, see docstring)",
                  bmsdb.find_asf(amc), unscored=JACKS_UNSCORED)
    doc = {"seed": seed, "source": str(cmu), "items": entries}
    (out / "truth.json").write_text(json.dumps(doc, indent=1))
    return doc


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cmu", default=str(ROOT.parent / "shared" / "mocap" / "cmu"))
    parser.add_argument("-o", "--out", default=str(ROOT / "bench" / "out" / "motif-bench"))
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    doc = build(Path(args.cmu), Path(args.out), args.seed)
    counts: dict[str, int] = {}
    for item in doc["items"]:
        for t in item["truth"] or [{"motif": "(negative)"}]:
            counts[t["motif"]] = counts.get(t["motif"], 0) + 1
    print(f"{len(doc['items'])} items in {args.out}")
    for k, v in sorted(counts.items()):
        print(f"  {k:28s} {v}")


if __name__ == "__main__":
    main()
