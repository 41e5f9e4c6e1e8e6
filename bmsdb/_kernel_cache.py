"""numba's on-disk cache (``cache=True``) checks a kernel against its own source
file only: a kernel that calls a compiled function of another module keeps the
machine code it was built with when only that other module changes (a checkout
switching branches, an edit of ``bmsdb._pairwise``), and then computes with the
old code. :func:`renew_stale` drops a module's cache files that are older than
a source it calls into, so numba compiles that module again."""
from __future__ import annotations

import os
from pathlib import Path


def renew_stale(module_file: str, *dependencies: str) -> list[Path]:
    """Delete the numba cache files of ``module_file`` (``__pycache__/<stem>.*.nbi``
    and ``.nbc`` beside it, numba's cache for a writable source tree) that are
    older than any of ``dependencies`` (source files). Returns the files
    deleted. A cache numba keeps elsewhere, or a file another process deletes
    first, is left to numba."""
    here = Path(module_file)
    try:
        newest = max(os.stat(d).st_mtime for d in dependencies)
        entries = list((here.parent / "__pycache__").glob(f"{here.stem}.*.nb[ic]"))
    except (OSError, ValueError):
        return []
    deleted = []
    for entry in entries:
        try:
            if entry.stat().st_mtime < newest:
                entry.unlink()
                deleted.append(entry)
        except OSError:     # another process renewed it first
            pass
    return deleted
