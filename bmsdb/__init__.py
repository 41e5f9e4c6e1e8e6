"""bmsdb: a motion-capture database indexed by the bilateral motion spectrum."""
from .clip import Clip, find_asf, read_clip
from .errors import (AmcError, AsfError, BmsdbError, BvhError, FormatVersionError, IntegrityError,
                     MetadataError, NotFoundError, ParameterError, ParseError,
                     SkeletonError, StoreError)
from .io import read_amc, read_asf, read_metadata_sheet, write_amc
from .skeleton import JOINT_SET_NAMES, JOINT_SETS, Skeleton

__version__ = "0.1.0"

__all__ = [
    "Clip", "read_clip", "find_asf", "read_asf", "read_amc", "write_amc",
    "read_metadata_sheet", "Skeleton", "JOINT_SETS", "JOINT_SET_NAMES",
    "BmsdbError", "ParseError", "AsfError", "AmcError", "BvhError", "MetadataError", "SkeletonError",
    "ParameterError", "NotFoundError", "StoreError", "FormatVersionError", "IntegrityError",
]
