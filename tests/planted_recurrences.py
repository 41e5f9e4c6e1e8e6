"""A small archive of real motion with one salsa phrase planted plainly, mirrored
(at 0.8x, 1x and 1.25x) and reversed, each copy between stretches of salsa that
occur nowhere else (CMU 60_10, bundled)."""
from __future__ import annotations

import bmsdb
from bmsdb.compose import concatenate, retime
from conftest import FIXTURES

PHRASE = (300, 420)            # source frames of 60_10 at 60 fps: 2 s
#: name -> (relation to the phrase, tempo of the copy)
COPIES = {"origin": ("plain", 1.0), "plain": ("plain", 1.0), "mirror": ("mirrored", 1.0),
          "mirror-slow": ("mirrored", 0.8), "mirror-fast": ("mirrored", 1.25),
          "backwards": ("reversed", 1.0)}
FILLER = 66                    # frames (1.1 s) of salsa before and after each copy


def planted_clips():
    """[(clip, (start, end) of the copy in source frames)] in COPIES's order."""
    salsa = bmsdb.read_clip(FIXTURES / "60_10.amc", fps=60)
    phrase = salsa.slice(*PHRASE)
    free = [s for s in range(0, salsa.frames - FILLER, FILLER)
            if s + FILLER <= PHRASE[0] or s >= PHRASE[1]]
    out = []
    for k, (name, (relation, tempo)) in enumerate(COPIES.items()):
        piece = phrase.mirrored() if relation == "mirrored" else phrase
        piece = piece.reversed() if relation == "reversed" else piece
        piece = retime(piece, tempo) if tempo != 1.0 else piece
        before = salsa.slice(free[2 * k], free[2 * k] + FILLER)
        after = salsa.slice(free[2 * k + 1], free[2 * k + 1] + FILLER)
        out.append((concatenate([before, piece, after], name=name),
                    (before.frames, before.frames + piece.frames)))
    return out
