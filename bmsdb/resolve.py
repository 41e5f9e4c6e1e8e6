"""Resolving a CLIP argument: a motion file, or else a clip of the archive (the
archive layer's one place for it; light to import, so ``bmsdb info FILE`` needs
no database)."""
from __future__ import annotations

import os
from pathlib import Path

from .clip import Clip, read_clip_with_sheet
from .errors import NotFoundError
from .io.formats import motion_suffixes


def names_a_file(ref, store=None) -> bool:
    """Whether a CLIP argument is a motion file (it exists, or has a motion
    format's suffix, or there is no archive to look a name up in)."""
    path = os.fspath(ref)
    return os.path.exists(path) or Path(path).suffix.lower() in motion_suffixes() or store is None


def load_clip(ref, *, asf=None, fps: float | None = None, meta=None, store=None,
              **options) -> Clip:
    """A clip from a motion file, or else by name from the archive at ``store``:
    the one place a CLIP argument is resolved. A file wins when it exists (or
    names a motion format); without ``fps`` or ``meta``, a metadata sheet beside
    the file gives the frame rate; ``fps`` overrides an archive clip's too."""
    path = os.fspath(ref)
    if names_a_file(path, store):
        return read_clip_with_sheet(path, asf=asf, fps=fps, meta=meta, **options)
    from .archive import Archive  # only for a name: reading a file needs no database
    if not Archive.exists(store):
        raise NotFoundError(f"no motion file {path!r}, and no archive at {store!r} to look it up in")
    with Archive.open(store) as archive:
        clip = archive.load_clip(path)
    if fps is not None:
        clip.fps = float(fps)
    return clip
