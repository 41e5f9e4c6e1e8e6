"""``bmsdb motifs``: segments and spectral motifs of one clip."""
from __future__ import annotations

from typing import Optional

import typer

from bmsdb.clip import load_clip
from bmsdb.motifs import analyse_clip

from ..main import store_of
from ..output import print_json, print_table


def register(app: typer.Typer) -> None:
    @app.command()
    def motifs(ctx: typer.Context,
               clip: str = typer.Argument(..., help="AMC file or archive clip name."),
               asf: Optional[str] = typer.Option(None, "--asf", help="ASF skeleton (default: beside the AMC)."),
               fps: Optional[float] = typer.Option(None, "--fps", help="Frame rate (default: metadata, else 120)."),
               json: bool = typer.Option(False, "--json", help="Print JSON: frames 0-based, end exclusive.")):
        """Segment a clip into phrases and list its motifs: stillness, state / path /
        palindromic repetition, symmetric motion, reflected state / path repetition,
        anti-phase and palindromic anti-phase, each with its interval, partner,
        period and a score in [0, 1]."""
        loaded = load_clip(clip, asf=asf, fps=fps, store=store_of(ctx))
        result = analyse_clip(loaded)
        if json:
            print_json(result.to_dict())
            return
        rate = result.fps
        seconds = lambda f: None if f is None else round(f / rate, 2)  # noqa: E731
        typer.echo(f"{result.clip}: {result.frames} frames at {rate:g} fps, "
                   f"{len(result.segments)} segments")
        print_table([{"segment": k, "from_s": seconds(a), "to_s": seconds(b)}
                     for k, (a, b) in enumerate(result.segments)])
        typer.echo("")
        print_table([{"motif": f.motif, "from_s": seconds(f.start), "to_s": seconds(f.end),
                      "partner_from_s": seconds(f.partner_start),
                      "partner_to_s": seconds(f.partner_end),
                      "period_s": seconds(f.period), "score": round(f.score, 2)}
                     for f in result.findings])
