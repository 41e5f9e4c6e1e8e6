"""The one table of bmsdb's versioned formats and the one check every reader of
a stored thing makes (anndata's habit: a version on everything written, old
versions read, newer ones refused with a clear message)."""
from __future__ import annotations

from .errors import FormatVersionError, StoreError

__version__ = "0.1.0"

#: format name -> the newest version this bmsdb writes and reads. Every older
#: version back to 1 is still read.
FORMAT_VERSIONS: dict[str, int] = {
    "bmsdb-archive": 1,        # archive.json
    "bmsdb-clip": 5,           # one HDF5 file per clip (2: any source format; 3: /spectra;
                               # 4: each group's attributes in one JSON header; 5: the
                               # spectrum's arrays coded before gzip, -0.0 given a code)
    "bmsdb-pose-index": 1,     # index/pose.json + pose.faiss + pose-states.npy
    "bmsdb-descriptors": 1,    # index/descriptors-*.json + .faiss
    "bmsdb-motion-graph": 2,   # bmsdb graph build's JSON (2: clips retargeted across rigs)
    "bmsdb-matches": 2,        # discovery/matches.npz: every recurrence discovery found
                               # (2: rows at the parameters' matching rate; 1: at 30 Hz, no rate)
}

#: The catalogue's schema: the newest script in migrations/versions/ (alembic's
#: revision; a test checks that it is alembic's head).
CATALOGUE_REVISION = "0004"

_WHAT = {"bmsdb-archive": "archive", "bmsdb-clip": "clip file", "bmsdb-pose-index": "pose index",
         "bmsdb-descriptors": "descriptor index", "bmsdb-motion-graph": "motion graph", "bmsdb-matches": "match table"}


def current(format_name: str) -> int:
    return FORMAT_VERSIONS[format_name]


def check_version(format_name: str, version, path, where: str = "") -> int:
    """The version, as an int, when this bmsdb reads it; else FormatVersionError
    for a newer one, StoreError for a missing or malformed one."""
    what = _WHAT[format_name] + (f" {where}" if where else "")
    newest = FORMAT_VERSIONS[format_name]
    try:
        number = int(version)
        if isinstance(version, bool) or number != version and str(number) != str(version):
            raise ValueError
    except (TypeError, ValueError):
        raise StoreError(f"{what} has no valid format_version ({version!r})", file=path) from None
    if number < 1:
        raise StoreError(f"{what} has no valid format_version ({version!r})", file=path)
    if number > newest:
        raise FormatVersionError(f"{what} has format_version {number}; this bmsdb reads "
                                 f"up to version {newest}: upgrade bmsdb", file=path)
    return number
