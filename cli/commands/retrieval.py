"""``bmsdb query ...``, ``bmsdb index ...`` and ``bmsdb cross``: retrieval over an archive."""
from __future__ import annotations

from typing import Optional

import typer

from bmsdb.errors import ParameterError
from bmsdb.query import parse_tempo

from ..main import store_of
from ..output import print_fields, print_json, print_table
from ..progress import progress_bar

query_app = typer.Typer(help="Search the archive: phrases, motifs, similar clips.",
                        no_args_is_help=True)
index_app = typer.Typer(help="The archive's faiss indexes (a cache of the clip files).",
                        no_args_is_help=True)


def _archive(ctx):
    from bmsdb.archive import Archive
    return Archive.open(store_of(ctx))


def _frames(start, end, from_s, to_s, fps):
    if from_s is not None or to_s is not None:
        if start is not None or end is not None:
            raise ParameterError("give the phrase in frames (--start/--end) or seconds "
                                 "(--from/--to), not both")
        if from_s is None or to_s is None:
            raise ParameterError("--from and --to go together")
        return int(round(from_s * fps)), int(round(to_s * fps))
    if start is None or end is None:
        raise ParameterError("give the phrase: --start S --end E (frames) or --from/--to (seconds)")
    return start, end


@query_app.command("phrase")
def query_phrase(ctx: typer.Context,
                 clip: str = typer.Argument(..., help="Archive clip name (or a motion file)."),
                 start: Optional[int] = typer.Option(None, "--start", help="First frame (0-based)."),
                 end: Optional[int] = typer.Option(None, "--end", help="End frame (exclusive)."),
                 from_s: Optional[float] = typer.Option(None, "--from", help="Start in seconds."),
                 to_s: Optional[float] = typer.Option(None, "--to", help="End in seconds."),
                 reflected: bool = typer.Option(False, "--reflected",
                                                help="Find the phrase mirrored (left and right swapped)."),
                 reversed_: bool = typer.Option(False, "--reversed", help="Find it played backwards."),
                 tempo: str = typer.Option("0.8-1.25", "--tempo", metavar="LOW-HIGH",
                                           help="Tempo range of hits (1.25 = faster); 1 for the "
                                                "same tempo only."),
                 top: int = typer.Option(10, "--top", help="How many hits: the best ones, "
                                                          "whatever their distance."),
                 max_deg: Optional[float] = typer.Option(None, "--max-deg",
                                                         help="Keep only hits within this mean "
                                                              "equivalent angle (default: no cap)."),
                 variant: str = typer.Option("paths", "--variant", metavar="NAME",
                                             help="paths: uniform tempo along each hit; band: "
                                                  "each step's tempo free within the range "
                                                  "(timing that varies, as people repeat)."),
                 footing: str = typer.Option("local", "--footing", metavar="NAME",
                                             help="local: each limb in the frame of the part "
                                                  "it hangs from (trunk frames levelled); "
                                                  "heading: the poses as the index stores them."),
                 exact: Optional[bool] = typer.Option(None, "--exact/--approximate",
                                                      help="Default: exact on flat indexes."),
                 json: bool = typer.Option(False, "--json", help="Print JSON.")):
        """Find repeats of a phrase everywhere in the archive: candidates from the pose
        index, verified on the exact cross-spectrum along (slanted, or for --reversed
        anti-) diagonals. The query's own place is not a hit; overlapping hits merge."""
        from bmsdb.retrieval import phrase_query
        with _archive(ctx) as archive:
            fps = _clip_fps(archive, clip)
            s, e = _frames(start, end, from_s, to_s, fps)
            hits = phrase_query(archive, clip, s, e, reflected=reflected, reversed=reversed_,
                                tempo=parse_tempo(tempo), top=top, exact=exact, max_deg=max_deg,
                                variant=variant, footing=footing)
        rows = [h.to_dict() for h in hits]
        if json:
            print_json({"hits": rows})
        else:
            print_table(rows, ["clip", "start", "end", "score", "distance_deg", "confidence",
                               "tempo", "reflected", "reversed"])


def _clip_fps(archive, clip) -> float:
    """The clip's frame rate: the catalogue's for an archive clip (its file is
    read, and any damage reported, by the query), else the AMC file's."""
    with archive.catalogue.session() as session:
        row = archive.catalogue.clip_by_name(session, clip)
        if row is not None:
            return row.fps
    from bmsdb.resolve import load_clip
    return load_clip(clip).fps


@query_app.command("motif")
def query_motif(ctx: typer.Context,
                name: str = typer.Argument(..., help="Motif name, e.g. anti_phase."),
                min_score: float = typer.Option(0.0, "--min-score", help="Lowest score kept."),
                top: Optional[int] = typer.Option(None, "--top", help="At most this many."),
                json: bool = typer.Option(False, "--json", help="Print JSON.")):
    """Segments with a motif, best score first."""
    from bmsdb.retrieval import motif_query
    with _archive(ctx) as archive:
        rows = motif_query(archive, name, min_score, top)
    if json:
        print_json({"motif": name, "hits": rows})
    else:
        print_table(rows, ["clip", "segment", "start_s", "end_s", "score", "period"])


@query_app.command("like")
def query_like(ctx: typer.Context,
               clip: str = typer.Argument(..., help="Archive clip name."),
               segment: Optional[int] = typer.Option(None, "--segment",
                                                     help="Compare this segment (0-based) instead."),
               top: int = typer.Option(10, "--top", help="How many."),
               json: bool = typer.Option(False, "--json", help="Print JSON.")):
    """Clips (or segments) whose motif descriptors are nearest to this one's."""
    from bmsdb.retrieval import like_query
    with _archive(ctx) as archive:
        rows = like_query(archive, clip, segment, top)
    if json:
        print_json({"clip": clip, "segment": segment, "hits": rows})
    else:
        print_table(rows)


@index_app.command("rebuild")
def index_rebuild(ctx: typer.Context,
                  factory: Optional[str] = typer.Option(None, "--factory",
                                                        help="faiss factory string (default by size: "
                                                             "Flat, or IVF<n>,Flat for large archives)."),
                  json: bool = typer.Option(False, "--json", help="Print JSON.")):
    """Build the pose and descriptor indexes anew from the clip files."""
    with _archive(ctx) as archive, progress_bar("indexing", json) as progress:
        status = archive.rebuild_index(progress=progress, factory=factory)
    print_json(status) if json else print_fields(list(status.items()))


@index_app.command("status")
def index_status_cmd(ctx: typer.Context, json: bool = typer.Option(False, "--json")):
    """What the index is (factory, size) and whether it agrees with the catalogue."""
    with _archive(ctx) as archive:
        status = archive.index_status()
    print_json(status) if json else print_fields(list(status.items()))
    if status["stale"]:
        raise typer.Exit(4)


def register(app: typer.Typer) -> None:
    app.add_typer(query_app, name="query")
    app.add_typer(index_app, name="index")

    @app.command()
    def cross(ctx: typer.Context,
              clip_a: str = typer.Argument(..., help="First clip (rows)."),
              clip_b: str = typer.Argument(..., help="Second clip (columns)."),
              out: str = typer.Option(..., "-o", "--out", help="PNG file to write."),
              npz: Optional[str] = typer.Option(None, "--npz", help="Also write Z, Zs, fps, frames."),
              json: bool = typer.Option(False, "--json", help="Print a JSON summary.")):
        """The bilateral cross-spectrum of two clips: Z_AB red, Z*_AB (A against the
        mirror of B) cyan; picture and, with --npz, the numbers."""
        from bmsdb.resolve import load_clip
        from bmsdb.picture import clip_picture, spectra_picture
        from bmsdb.spectra import clip_spectra
        store = store_of(ctx)
        a, b = load_clip(clip_a, store=store), load_clip(clip_b, store=store)
        if npz:
            spectra = clip_spectra(a, b)
            picture = spectra_picture(spectra)
            spectra.save_npz(npz)
        else:
            picture = clip_picture(a, b)
        picture.save(out)
        summary = {"png": out, "npz": npz, "clip": a.name, "vs": b.name,
                   "frames": a.frames, "vs_frames": b.frames}
        print_json(summary) if json else print_fields([(k, v) for k, v in summary.items() if v])
