"""The archive's match table (every recurrence discovery found, bmsdb.families's
MatchTable) in one versioned .npz file beside the catalogue, so ingest and rm
re-form families without comparing every clip again. Written under a temporary
name and renamed."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..errors import StoreError
from ..versions import check_version, current

FORMAT = "bmsdb-matches"
FILE_NAME = "matches.npz"


def match_path(root) -> Path:
    return Path(root) / "discovery" / FILE_NAME


def write_matches(root, arrays: dict[str, np.ndarray], parameters: dict, temp: Path | None = None) -> Path:
    """Write the arrays to a temporary file and return it (``commit_matches``
    renames it into place once the catalogue has committed)."""
    path = match_path(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    temp = temp or path.with_name(f".{FILE_NAME}.{os.getpid()}.part")
    meta = json.dumps({"format": FORMAT, "format_version": current(FORMAT), "parameters": parameters})
    try:
        with open(temp, "wb") as fh:
            np.savez(fh, meta=np.array(meta), **arrays)
    except OSError as exc:
        temp.unlink(missing_ok=True)
        raise StoreError(f"cannot write the match table: {exc.strerror or exc}", file=str(temp)) from None
    return temp


def commit_matches(root, temp: Path) -> None:
    os.replace(temp, match_path(root))


def read_matches(root) -> tuple[dict[str, np.ndarray], dict] | None:
    """(arrays, parameters), or None when discovery never ran."""
    path = match_path(root)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {k: data[k] for k in data.files if k != "meta"}
    except (OSError, ValueError, KeyError) as exc:
        raise StoreError(f"unreadable match table: {exc}", file=str(path)) from None
    if meta.get("format") != FORMAT:
        raise StoreError("not a bmsdb match table", file=str(path))
    check_version(FORMAT, meta.get("format_version"), str(path))
    return arrays, meta.get("parameters", {})


def remove_matches(root) -> None:
    match_path(root).unlink(missing_ok=True)
