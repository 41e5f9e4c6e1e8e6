"""Storage: HDF5 clip files, the SQL catalogue and its migrations, the archive folder.

Only this package knows HDF5 and SQL; :mod:`bmsdb.archive` composes it with the
readers and kinematics.
"""
from .catalogue import Catalogue, describe_url, make_engine
from .check import CheckReport, Problem, check_archive
from .folder import ARCHIVE_FORMAT_VERSION, ArchiveFolder
from .hdf5 import (FORMAT_VERSION, QUATERNION_STORAGE, ClipFile, get_derived_from,
                   publish, put_derived, read_clip_file, write_clip_file)
from .migrate import current_revision, downgrade, head_revision, schema_drift, upgrade

__all__ = [
    "ArchiveFolder", "ARCHIVE_FORMAT_VERSION", "Catalogue", "make_engine", "describe_url",
    "ClipFile", "FORMAT_VERSION", "QUATERNION_STORAGE", "write_clip_file", "read_clip_file",
    "publish", "put_derived", "get_derived_from", "check_archive", "CheckReport", "Problem",
    "upgrade", "downgrade", "current_revision", "head_revision", "schema_drift",
]
