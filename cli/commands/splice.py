"""``bmsdb splice`` and ``bmsdb graph build|show|walk``: splice points between
two clips, motion graphs over many, and random walks through them as AMC."""
from __future__ import annotations

from typing import List, Optional

import typer

from bmsdb.resolve import load_clip
from bmsdb.errors import ParameterError
from bmsdb.graphs import build_graph_file, graph_walk
from bmsdb.motion_graph import load_graph
from bmsdb.splice import (DEFAULT_MIN_SEPARATION_S, DEFAULT_THRESHOLD_DEG, DEFAULT_WINDOW_S,
                          clip_splice_points)

from ..main import store_of
from ..output import print_fields, print_json, print_table
from ..progress import progress_bar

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
    graph = typer.Typer(help="Motion graphs: clips joined at their splice points "
                             "(also into mirror images), and random walks through them.",
                        no_args_is_help=True)
    graph.command("build")(build)
    graph.command("show")(show)
    graph.command("walk")(walk)
    app.add_typer(graph, name="graph")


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


def build(ctx: typer.Context,
          clips: Optional[List[str]] = typer.Argument(
              None, help="AMC files or archive names (default: every clip of the archive)."),
          out: str = typer.Option(..., "-o", "--out", help="Graph file to write (JSON)."),
          mirrored: bool = typer.Option(True, "--mirrored/--no-mirrored",
                                        help="Transitions into mirror images too (default on)."),
          window: float = typer.Option(DEFAULT_WINDOW_S, "--window", help=WINDOW_HELP),
          threshold: float = typer.Option(DEFAULT_THRESHOLD_DEG, "--threshold",
                                          help=THRESHOLD_HELP),
          top: int = typer.Option(0, "--top", help="At most K transitions per pair of clips "
                                                   "(default 0: all)."),
          separation: float = typer.Option(DEFAULT_MIN_SEPARATION_S, "--separation",
                                           help=SEPARATION_HELP),
          joints: str = typer.Option("paper", "--joints", help=JOINTS_HELP),
          fps: Optional[float] = typer.Option(None, "--fps", help=FPS_HELP),
          json: bool = typer.Option(False, "--json", help="Print the summary as JSON.")):
    """Build a motion graph: splice points between every pair of clips (and each
    with itself), pieces as nodes, pruned to the largest strongly connected part."""
    if top < 0:
        raise ParameterError(f"--top must be 0 (all) or more, got {top}")
    with progress_bar("graph", quiet=json) as progress:
        graph = build_graph_file(clips or [], out, store=store_of(ctx), fps=fps,
                                 progress=progress, mirrored=mirrored, window_s=window,
                                 threshold_deg=threshold, min_separation_s=separation,
                                 top_per_pair=top or None, joints=_joints(joints))
    _render_summary(graph.summary(), json)
    if not json:
        typer.echo(f"wrote {out}", err=True)


def show(graph_file: str = typer.Argument(..., help="Graph file (from `bmsdb graph build`)."),
         json: bool = typer.Option(False, "--json", help="Print JSON.")):
    """Nodes, edges, clips, mirrored edges and total seconds of a motion graph."""
    _render_summary(load_graph(graph_file).summary(), json)


def _render_summary(summary: dict, json: bool) -> None:
    if json:
        print_json(summary)
        return
    print_fields([("clips", summary["clips"]), ("nodes", summary["nodes"]),
                  ("edges", summary["edges"]), ("transitions", summary["transitions"]),
                  ("mirrored_edges", summary["mirrored_edges"]),
                  ("seconds", summary["seconds"]), ("fps", summary["fps"]),
                  ("threshold_deg", summary["parameters"]["threshold_deg"]),
                  ("window_s", round(summary["parameters"]["window_s"], 4)),
                  ("before_pruning", f"{summary['unpruned'].get('nodes')} nodes, "
                                     f"{summary['unpruned'].get('edges')} edges")])
    typer.echo("")
    print_table(summary["per_clip"])


def walk(ctx: typer.Context,
         graph_file: str = typer.Argument(..., help="Graph file (from `bmsdb graph build`)."),
         seconds: float = typer.Option(30.0, "--seconds", help="Length of the walk (default 30)."),
         seed: Optional[int] = typer.Option(None, "--seed", help="Random seed (default: fresh)."),
         out: str = typer.Option(..., "-o", "--out", help="File to write: .amc or .bvh "
                                 "(without a suffix: the clips' own format)."),
         json: bool = typer.Option(False, "--json", help="Print what was written as JSON.")):
    """Synthesize a random walk through a motion graph: segments joined with their
    heading and root position aligned, blended over the window, written as AMC
    (with the skeleton's ASF beside it as OUT.asf when there is none) or BVH."""
    result = graph_walk(graph_file, seconds, out, seed=seed, store=store_of(ctx))
    if json:
        print_json(result)
        return
    typer.echo(f"wrote {result['out']}: {result['frames']} frames at {result['fps']:g} fps "
               f"({result['seconds']:g} s), {result['transitions']} transitions, "
               f"{result['mirrored_segments']} mirrored segments")
    if result["asf"]:
        typer.echo(f"skeleton: {result['asf']} (read it with `bmsdb info {result['amc']}`)")
    elif result["format"] == "amc":
        typer.echo(f"skeleton: that of clip {result['skeleton']} (give it with --asf)")
