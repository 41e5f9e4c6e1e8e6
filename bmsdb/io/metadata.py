"""Metadata sheets: tab-separated, one row per clip, in the format of CMU's index
(``trial_id``, ``framerate``, any other columns)."""
from __future__ import annotations

import math
import os

from ..errors import MetadataError
from ._text import decode_text, read_bytes

ID_COLUMNS = ("trial_id", "clip", "name")


def read_metadata_sheet(path) -> dict[str, dict[str, str]]:
    """Read a TSV sheet. Returns {clip name: {column: text}}; the id column is
    ``trial_id`` (or ``clip``/``name``); ``framerate`` must be a positive number."""
    path = os.fspath(path)
    text = decode_text(read_bytes(path, "metadata sheet", MetadataError), path,
                       "metadata sheet", MetadataError)
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise MetadataError("empty metadata sheet: the first line must name the columns",
                            file=path, line=1)
    header = [h.strip() for h in lines[0].split("\t")]
    key = next((c for c in ID_COLUMNS if c in header), None)
    if key is None:
        raise MetadataError(f"no id column: the header needs one of {', '.join(ID_COLUMNS)}",
                            file=path, line=1)
    if len(set(header)) != len(header):
        raise MetadataError("a column name appears twice in the header", file=path, line=1)
    rows: dict[str, dict[str, str]] = {}
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split("\t")
        if len(cells) > len(header):
            raise MetadataError(f"{len(cells)} cells for {len(header)} columns", file=path, line=n)
        row = dict(zip(header, (c.strip() for c in cells)))
        clip = row.get(key, "")
        if not clip:
            raise MetadataError(f"empty {key}", file=path, line=n)
        if clip in rows:
            raise MetadataError(f"{key} {clip!r} appears twice", file=path, line=n)
        if row.get("framerate"):
            try:
                fps = float(row["framerate"])
            except ValueError:
                fps = math.nan
            if not (math.isfinite(fps) and fps > 0):
                raise MetadataError(f"framerate {row['framerate']!r} is not a positive number",
                                    file=path, line=n)
        rows[clip] = row
    return rows
