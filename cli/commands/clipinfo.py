"""``bmsdb info`` and ``bmsdb mirror``: one clip, read and described or mirrored."""
from __future__ import annotations

from typing import Optional

import typer

from ..main import store_of
from ..output import print_fields, print_json

ASF_OPTION = typer.Option(None, "--asf", help="ASF skeleton (default: found beside the AMC).")
FPS_OPTION = typer.Option(None, "--fps", help="Frame rate (default: metadata, else 120).")


def register(app: typer.Typer) -> None:
    @app.command()
    def info(ctx: typer.Context,
             clip: str = typer.Argument(..., help="AMC file or archive clip name."),
             asf: Optional[str] = ASF_OPTION, fps: Optional[float] = FPS_OPTION,
             json: bool = typer.Option(False, "--json", help="Print JSON.")):
        """Frames, frame rate, duration, joints, skeleton height and bones of a clip."""
        from bmsdb.clip import clip_summary
        from bmsdb.resolve import load_clip
        summary = clip_summary(load_clip(clip, asf=asf, fps=fps, store=store_of(ctx)))
        if json:
            print_json(summary)
        else:
            print_fields([("clip", summary["clip"]), ("frames", summary["frames"]),
                          ("fps", summary["fps"]), ("duration_s", summary["duration_s"]),
                          ("height_m", summary["height_m"]),
                          ("bones", len(summary["bones"])),
                          ("joints", " ".join(summary["joints"])),
                          ("skeleton", summary["skeleton"]), ("source", summary["source"])])

    @app.command()
    def mirror(ctx: typer.Context,
               clip: str = typer.Argument(..., help="AMC file or archive clip name."),
               out: str = typer.Option(..., "-o", "--out", help="AMC file to write."),
               asf: Optional[str] = ASF_OPTION, fps: Optional[float] = FPS_OPTION):
        """Write the mirror image of a clip (left and right swapped) as an AMC file."""
        from bmsdb.resolve import load_clip
        mirrored = load_clip(clip, asf=asf, fps=fps, store=store_of(ctx)).mirrored()
        mirrored.write_amc(out)
        typer.echo(f"wrote {out} ({mirrored.frames} frames, mirror of {clip})", err=True)
