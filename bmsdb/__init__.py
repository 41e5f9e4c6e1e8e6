"""bmsdb: a motion-capture database indexed by the bilateral motion spectrum.

The public names below are imported on first use (PEP 562), so that a command
that needs none of the numerics (``bmsdb ls``) does not pay for numpy."""
from __future__ import annotations

import importlib

from .errors import (AmcError, AsfError, BmsdbError, BvhError, FormatVersionError, IntegrityError,
                     MetadataError, NotFoundError, ParameterError, ParseError,
                     SkeletonError, StoreError)
from .versions import __version__

#: public name -> the module that defines it
_LAZY = {
    "Clip": ".clip", "read_clip": ".clip", "find_asf": ".clip",
    "read_amc": ".io", "read_asf": ".io", "read_metadata_sheet": ".io", "write_amc": ".io",
    "Motion": ".motion",
    "Skeleton": ".skeleton", "ROLE_JOINT_SETS": ".skeleton", "JOINT_SET_NAMES": ".skeleton",
}


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'bmsdb' has no attribute {name!r}")
    value = getattr(importlib.import_module(_LAZY[name], __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "Clip", "read_clip", "find_asf", "read_asf", "read_amc", "write_amc",
    "read_metadata_sheet", "Skeleton", "Motion", "ROLE_JOINT_SETS", "JOINT_SET_NAMES",
    "BmsdbError", "ParseError", "AsfError", "AmcError", "BvhError", "MetadataError",
    "SkeletonError",
    "ParameterError", "NotFoundError", "StoreError", "FormatVersionError", "IntegrityError",
]
