"""Options every command that reads a motion file shares (one definition each)."""
from __future__ import annotations

import typer

ASF_OPTION = typer.Option(None, "--asf", help="ASF skeleton of an AMC file (default: found "
                                              "beside it by CMU naming, 07_01.amc -> 07.asf).")
FPS_OPTION = typer.Option(None, "--fps", help="Frame rate (default: a metadata sheet beside "
                                              "the file, else the file's own (BVH), else 120).")
UNIT_OPTION = typer.Option(None, "--unit", help="BVH length unit: cm, m, mm or inch (default: "
                                                "guessed from the skeleton's size).")
UP_OPTION = typer.Option(None, "--up", help="BVH up axis: y or z (default: found from the "
                                            "posed body).")
RIG_OPTION = typer.Option(None, "--rig", help="Rig file (TOML) naming twins, roles or mirror "
                                              "reflections where joint names say nothing.")


def read_options(unit=None, up=None, rig=None) -> dict:
    """The BVH reader's options that were given."""
    return {k: v for k, v in (("unit", unit), ("up", up), ("rig", rig)) if v is not None}
