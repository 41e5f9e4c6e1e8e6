"""``bmsdb motifs``: segments and spectral motifs of one clip."""
from __future__ import annotations

from typing import Optional

import typer

from ..options import ASF_OPTION, FPS_OPTION, RIG_OPTION, UNIT_OPTION, UP_OPTION, read_options

from ..main import store_of
from ..output import print_json, print_table


def register(app: typer.Typer) -> None:
    @app.command()
    def motifs(ctx: typer.Context,
               clip: str = typer.Argument(..., help="Motion file (AMC, BVH) or archive clip name."),
               asf: Optional[str] = ASF_OPTION, fps: Optional[float] = FPS_OPTION,
               unit: Optional[str] = UNIT_OPTION, up: Optional[str] = UP_OPTION,
               rig: Optional[str] = RIG_OPTION,
               json: bool = typer.Option(False, "--json", help="Print JSON: frames 0-based, end exclusive.")):
        """Segment a clip into phrases and list its motifs: stillness, state / path /
        palindromic repetition, symmetric motion, reflected state / path repetition,
        anti-phase and palindromic anti-phase, each with its interval, partner,
        period and a score in [0, 1]."""
        from bmsdb.retrieval import clip_motif_document
        doc = clip_motif_document(clip, asf=asf, fps=fps, store=store_of(ctx),
                                  **read_options(unit, up, rig))
        if json:
            print_json(doc)
            return
        rate = doc["fps"]
        seconds = lambda f: None if f is None else round(f / rate, 2)  # noqa: E731
        typer.echo(f"{doc['clip']}: {doc['frames']} frames at {rate:g} fps, "
                   f"{len(doc['segments'])} segments")
        print_table([{"segment": k, "from_s": seconds(s["start"]), "to_s": seconds(s["end"])}
                     for k, s in enumerate(doc["segments"])])
        typer.echo("")
        print_table([{"motif": m["motif"], "from_s": seconds(m["start"]), "to_s": seconds(m["end"]),
                      "partner_from_s": seconds(m["partner_start"]),
                      "partner_to_s": seconds(m["partner_end"]),
                      "period_s": seconds(m["period"]), "score": round(m["score"], 2)}
                     for m in doc["motifs"]])
