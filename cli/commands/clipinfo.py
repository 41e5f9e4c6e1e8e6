"""``bmsdb info`` and ``bmsdb mirror``: one clip, read and described or mirrored."""
from __future__ import annotations

from typing import Optional

import typer

from ..main import store_of
from ..output import print_fields, print_json

from ..options import ASF_OPTION, FPS_OPTION, RIG_OPTION, UNIT_OPTION, UP_OPTION, read_options


def register(app: typer.Typer) -> None:
    @app.command()
    def info(ctx: typer.Context,
             clip: str = typer.Argument(..., help="Motion file (AMC, BVH) or archive clip name."),
             asf: Optional[str] = ASF_OPTION, fps: Optional[float] = FPS_OPTION,
             unit: Optional[str] = UNIT_OPTION, up: Optional[str] = UP_OPTION,
             rig: Optional[str] = RIG_OPTION,
             json: bool = typer.Option(False, "--json", help="Print JSON.")):
        """Frames, frame rate, duration, format, rig, joints, height and roles of a clip."""
        from bmsdb.clip import clip_summary
        from bmsdb.resolve import load_clip
        summary = clip_summary(load_clip(clip, asf=asf, fps=fps, store=store_of(ctx),
                                         **read_options(unit, up, rig)))
        if json:
            print_json(summary)
        else:
            print_fields([("clip", summary["clip"]), ("frames", summary["frames"]),
                          ("fps", summary["fps"]), ("duration_s", summary["duration_s"]),
                          ("height_m", summary["height_m"]),
                          ("format", summary["format"]), ("rig", summary["rig"]),
                          ("unit", summary["unit"]), ("up", summary["up"]),
                          ("bones", len(summary["bones"])),
                          ("joints", " ".join(summary["joints"])),
                          ("roles", " ".join(f"{r}={j}" for r, j in summary["roles"].items())),
                          ("skeleton", summary["skeleton"]), ("source", summary["source"])])

    @app.command()
    def mirror(ctx: typer.Context,
               clip: str = typer.Argument(..., help="Motion file (AMC, BVH) or archive clip name."),
               out: str = typer.Option(..., "-o", "--out",
                                       help="File to write; its suffix (.amc, .bvh) names the format."),
               asf: Optional[str] = ASF_OPTION, fps: Optional[float] = FPS_OPTION,
               unit: Optional[str] = UNIT_OPTION, up: Optional[str] = UP_OPTION,
               rig: Optional[str] = RIG_OPTION):
        """Write the mirror image of a clip (left and right swapped, reflected through the
        body's sagittal plane) in the format the output's suffix names."""
        from bmsdb.resolve import load_clip
        mirrored = load_clip(clip, asf=asf, fps=fps, store=store_of(ctx),
                             **read_options(unit, up, rig)).mirrored()
        mirrored.write(out)
        typer.echo(f"wrote {out} ({mirrored.frames} frames, mirror of {clip})", err=True)
