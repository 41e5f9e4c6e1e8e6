"""``bmsdb splice``: splice points between two clips."""
from __future__ import annotations

from typing import Optional

import typer

from bmsdb.clip import load_clip
from bmsdb.errors import ParameterError
from bmsdb.splice import (DEFAULT_MIN_SEPARATION_S, DEFAULT_THRESHOLD_DEG, DEFAULT_WINDOW_S,
                          clip_splice_points)

from ..main import store_of
from ..output import print_json, print_table

WINDOW_HELP = (f"Matching (and blending) window in seconds, the whole 2w+1 frames "
               f"(default {DEFAULT_WINDOW_S:.3g}: 41 frames at 120 fps).")
THRESHOLD_HELP = (f"Largest windowed distance kept, as an equivalent angle in degrees "
                  f"(default {DEFAULT_THRESHOLD_DEG:g}).")
SEPARATION_HELP = (f"Splice points closer than this (seconds, in both clips) count as one "
                   f"(default {DEFAULT_MIN_SEPARATION_S:g}).")
JOINTS_HELP = "Joint set: paper, all, spine, legs, arms, or bone names separated by commas."
FPS_HELP = "Frame rate for every clip (default: metadata, else 120)."


def _joints(text: str):
    return [n.strip() for n in text.split(",") if n.strip()] if "," in text else text


def register(app: typer.Typer) -> None:
    app.command("splice")(splice)


def splice(ctx: typer.Context,
           clip_a: str = typer.Argument(..., help="Clip to leave (AMC file or archive name)."),
           clip_b: str = typer.Argument(..., help="Clip to continue into."),
           mirrored: bool = typer.Option(False, "--mirrored",
                                         help="Also continue into the mirror image of CLIP_B."),
           window: float = typer.Option(DEFAULT_WINDOW_S, "--window", help=WINDOW_HELP),
           threshold: float = typer.Option(DEFAULT_THRESHOLD_DEG, "--threshold",
                                           help=THRESHOLD_HELP),
           top: int = typer.Option(10, "--top", help="Best K transitions (default 10; 0: all)."),
           separation: float = typer.Option(DEFAULT_MIN_SEPARATION_S, "--separation",
                                            help=SEPARATION_HELP),
           joints: str = typer.Option("paper", "--joints", help=JOINTS_HELP),
           fps: Optional[float] = typer.Option(None, "--fps", help=FPS_HELP),
           json: bool = typer.Option(False, "--json", help="Print JSON (frames 0-based).")):
    """Splice points: frames i of CLIP_A where CLIP_B (or its mirror) can take
    over at frame j, by the heading-free windowed distance of the two motions,
    lowest first."""
    if top < 0:
        raise ParameterError(f"--top must be 0 (all) or more, got {top}")
    store = store_of(ctx)
    a = load_clip(clip_a, fps=fps, store=store)
    b = load_clip(clip_b, fps=fps, store=store)
    found = clip_splice_points(a, b, mirrored=mirrored, window_s=window, threshold_deg=threshold,
                               min_separation_s=separation, top=top or None,
                               joints=_joints(joints))
    rows = [dict(t.to_dict(), distance_deg=round(t.distance_deg, 4)) for t in found]
    if json:
        print_json({"transitions": rows,
                    "parameters": {"window_s": window, "threshold_deg": threshold,
                                   "mirrored": mirrored, "top": top or None,
                                   "separation_s": separation, "joints": joints,
                                   "fps": a.fps, "root": "heading-free"}})
        return
    if not rows:
        typer.echo(f"no transitions from {a.name} into {b.name} under {threshold:g}°", err=True)
        return
    print_table(rows, ["from_clip", "from_frame", "to_clip", "to_frame", "mirrored",
                       "distance_deg"])
