"""``bmsdb spectrum``: the bilateral motion spectrum of a clip (or two) as a PNG,
and optionally its raw arrays as an .npz."""
from __future__ import annotations

from enum import Enum
from typing import Optional

import typer

from ..options import FPS_OPTION, RIG_OPTION, UNIT_OPTION, UP_OPTION, read_options

from bmsdb.resolve import load_clip
from bmsdb.errors import ParameterError
from bmsdb.picture import (DEFAULT_THETA_MAX, MAX_SIDE, clip_picture, spectra_picture,
                           stored_picture)
from bmsdb.spectra import MAX_DIRECT_VALUES, clip_spectra

from ..main import store_of
from ..output import print_fields, print_json


class Metric(str, Enum):
    paper = "paper"
    chordal = "chordal"


class View(str, Enum):
    square = "square"
    triangle = "triangle"


HELP = (
    "Draw the bilateral motion spectrum of CLIP: Z (how each moment resembles every other) "
    "in red, Z* (how it resembles every mirrored moment) in cyan, white where both are high. "
    "With --vs, the cross-spectra of CLIP (rows) against CLIP2 (columns): Z_AB and Z*_AB, "
    "CLIP against the mirror image of CLIP2.\n\n"
    "Brightness is linear in the equivalent angle: 0° (identical) is full brightness, "
    "--theta-max degrees and beyond are black. The map is drawn as a legend and stored in "
    "the PNG's text metadata (key 'bmsdb').\n\n"
    f"Any length: a spectrum of more than {MAX_SIDE} frames a side is decimated (each pixel "
    "the mean of a block of frames) and computed in tiles, in bounded memory (under 40 MB "
    "+ 3 KB per frame). --npz also writes the whole raw arrays Z and Zs (float64) with fps, "
    f"frames and the parameters; it refuses spectra of more than {MAX_DIRECT_VALUES:,} "
    "values per array (6000 × 6000 frames, 288 MB each): for longer clips use the PNG, or "
    "bmsdb.spectra.spectrum_tiles from Python.\n\n"
    "An archive clip's picture is drawn from the spectrum stored in its clip file (paper "
    "metric and joints, heading-free root; block means over the 30 fps analysis frames, "
    "at most 1024 pixels a side) unless --recompute, --vs, --npz or other settings ask "
    "for more; --annotate then reads the stored spectrum too.")


def stored_spectra_of(ref: str, store):
    """The stored spectrum of an archive clip named ``ref`` (None for a file, or a
    clip file written before spectra were stored)."""
    import os

    if store is None or os.path.exists(ref):
        return None
    from bmsdb.archive import Archive
    from bmsdb.store.hdf5 import read_stored_spectra
    if not Archive.exists(store):
        return None
    with Archive.open(store) as archive:
        return read_stored_spectra(archive.clip_path(ref))


def register(app: typer.Typer) -> None:
    @app.command(help=HELP)
    def spectrum(
        ctx: typer.Context,
        clip: str = typer.Argument(..., help="AMC file or archive clip name."),
        out: str = typer.Option(..., "-o", "--out", help="PNG file to write."),
        vs: Optional[str] = typer.Option(None, "--vs", metavar="CLIP2",
                                         help="Second clip: draw the cross-spectra."),
        metric: Metric = typer.Option(Metric.paper, "--metric",
                                      help="paper: 1 - |q·p|; chordal: 1 - (q·p)²."),
        joints: str = typer.Option("paper", "--joints", metavar="SET",
                                   help="Joint set: paper (15), all, spine, legs, arms."),
        root: str = typer.Option("heading-free", "--root", metavar="MODE",
                                 help="Root: heading-free, full, none."),
        view: View = typer.Option(View.square, "--view",
                                  help="square, or triangle (upper triangle turned 45°, "
                                       "time along the bottom; one clip only)."),
        theta_max: float = typer.Option(DEFAULT_THETA_MAX, "--theta-max", metavar="DEG",
                                        help="Equivalent angle drawn black."),
        npz: Optional[str] = typer.Option(None, "--npz", metavar="OUT.npz",
                                          help="Also write Z, Zs, fps, frames, parameters."),
        asf: Optional[str] = typer.Option(None, "--asf", help="ASF of CLIP "
                                          "(default: found beside the AMC)."),
        vs_asf: Optional[str] = typer.Option(None, "--vs-asf", help="ASF of CLIP2."),
        fps: Optional[float] = FPS_OPTION,
        unit: Optional[str] = UNIT_OPTION, up: Optional[str] = UP_OPTION,
        rig: Optional[str] = RIG_OPTION,
        annotate: bool = typer.Option(False, "--annotate",
                                      help="Mark the clip's motifs (triangle view): stripes, "
                                           "repeated states, and a timeline under the axis."),
        recompute: bool = typer.Option(False, "--recompute",
                                       help="Compute an archive clip's spectrum from its "
                                            "states (every frame pair) instead of reading "
                                            "the stored one."),
        json: bool = typer.Option(False, "--json", help="Print a JSON summary."),
    ):
        store = store_of(ctx)
        reading = read_options(unit, up, rig)
        clip_a = load_clip(clip, asf=asf, fps=fps, store=store, **reading)
        clip_b = None if vs is None else load_clip(vs, asf=vs_asf, fps=fps, store=store,
                                                   **reading)
        options = dict(metric=metric.value, joints=joints, root=root)
        stored = None
        if not (recompute or vs is not None or npz is not None or fps is not None):
            stored = stored_spectra_of(clip, store)
            made = None if stored is None else stored.params
            if made is not None and (made.metric, made.joints, made.root) != tuple(options.values()):
                stored = None
        if npz is not None:
            spectra = clip_spectra(clip_a, clip_b, **options)
            picture = spectra_picture(spectra, view=view.value, theta_max=theta_max)
        elif stored is not None:
            picture = stored_picture(stored, view=view.value, theta_max=theta_max,
                                     clip=clip_a.name)
        else:
            picture = clip_picture(clip_a, clip_b, view=view.value, theta_max=theta_max,
                                   **options)
        if annotate:
            from bmsdb.motifs import analyse_clip
            from bmsdb.picture import annotate_motifs
            if clip_b is not None:
                raise ParameterError("--annotate marks one clip's motifs; leave out --vs")
            picture = annotate_motifs(picture, analyse_clip(clip_a, spectra=stored).findings)
        picture.save(out)
        if npz is not None:
            spectra.save_npz(npz)
        meta = picture.metadata
        summary = {"png": out, "npz": npz, "clip": meta["clip"], "vs": meta["vs"],
                   "frames": meta["frames"], "fps": meta["fps"],
                   "vs_frames": meta["vs_frames"] if vs else None,
                   "vs_fps": meta["vs_fps"] if vs else None,
                   "metric": meta["metric"], "joints": meta["joints"],
                   "root": meta["root"], "view": meta["view"],
                   "frames_per_pixel": meta["block"], "contrast": meta["contrast_text"],
                   "spectrum": "stored" if stored is not None else "computed"}
        if json:
            print_json(summary)
        else:
            print_fields([(k, v) for k, v in summary.items() if v is not None])
