"""``bmsdb symmetry``: how symmetric a walk is, body part by body part (issue 17)."""
from __future__ import annotations

from typing import Optional

import typer

from ..main import store_of
from ..output import print_json, print_table


def _archive_table(ctx, json: bool) -> None:
    from bmsdb.archive import Archive
    from bmsdb.store.symmetry_rows import stored_symmetry
    with Archive.open(store_of(ctx)) as archive, archive.catalogue.session() as s:
        figures = stored_symmetry(s)
    rows = []
    for name in sorted(figures, key=lambda n: _legs(figures[n]) or 0.0):
        doc = figures[name]
        parts = {p["part"]: p["symmetry"] for p in doc["parts"]}
        affected = doc.get("affected")
        rows.append({"clip": name, "stride_s": doc["stride_s"], "cycles": doc["cycles"],
                     **parts, "affected": (f"{affected['side']} {affected['part']}"
                                           if affected else "-")})
    if json:
        print_json([{"clip": name, **figures[name]} for name in (r["clip"] for r in rows)])
    else:
        print_table(rows)


def _legs(doc: dict):
    return next((p["symmetry"] for p in doc["parts"] if p["part"] == "legs"), None)


def register(app: typer.Typer) -> None:
    @app.command()
    def symmetry(ctx: typer.Context,
                 clip: Optional[str] = typer.Argument(None, help="Motion file or archive clip name."),
                 parts: Optional[str] = typer.Option(None, "--parts", help="Comma-separated parts "
                                                     "(body, legs, hips, knees, arms, spine; "
                                                     "default all)."),
                 asf: Optional[str] = typer.Option(None, "--asf", help="ASF skeleton (default: beside the AMC)."),
                 fps: Optional[float] = typer.Option(None, "--fps", help="Frame rate (default: metadata, else the file's, else 120)."),
                 html: Optional[str] = typer.Option(None, "--html", metavar="REPORT.html",
                                                    help="Write the self-contained HTML report."),
                 archive: bool = typer.Option(False, "--archive", help="Tabulate every walk of "
                                              "the archive from its stored figures."),
                 json: bool = typer.Option(False, "--json", help="Print the figures as JSON.")):
        """Symmetry of a gait per body part from the mirror band of Z*: the stride,
        and per part the anti-phase strength, its phase (0.5 of the stride when
        symmetric) and a symmetry index in [0, 1] with a 95 % interval; the affected
        side and part; Robinson's indices and Plotnik's PCI beside them. A clip
        with no gait says so."""
        if archive:
            if clip is not None:
                raise typer.BadParameter("give a CLIP or --archive, not both")
            _archive_table(ctx, json)
            return
        if clip is None:
            raise typer.BadParameter("give a CLIP (or --archive)")
        from bmsdb.resolve import load_clip
        from bmsdb.symmetry import clip_symmetry
        chosen = None if parts is None else [p.strip() for p in parts.split(",") if p.strip()]
        loaded = load_clip(clip, asf=asf, fps=fps, store=store_of(ctx))
        result = clip_symmetry(loaded, chosen)
        if html:
            from bmsdb.report import symmetry_html, write_report
            write_report(html, symmetry_html(loaded, result))
        if json:
            print_json(result.to_dict())
            return
        for line in result.summary():
            typer.echo(line)
        if result.gait:
            typer.echo("")
            print_table([{"part": p["part"], "symmetry": p["symmetry"],
                          "ci": f"{p['ci'][0]:.2f}-{p['ci'][1]:.2f}",
                          "strength": p["strength"], "phase": p["phase"]}
                         for p in result.parts])
            c = result.classic
            typer.echo("")
            print_table([{"joint": k, "rom_left_deg": v["left_deg"],
                          "rom_right_deg": v["right_deg"], "robinson_si_%": v["si"]}
                         for k, v in c["rom"].items()])
            pci = c["pci"]
            typer.echo(f"\nstep-time SI {c['step_time_si']} %, PCI "
                       f"{'-' if pci is None else round(pci['pci'], 2)} %")
        if html:
            typer.echo(f"report written to {html}")
