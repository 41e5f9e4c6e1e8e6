"""One error hierarchy for everything bmsdb can refuse.

Every error carries, where it is known, the file, the line (1-based) and the
clip it concerns, and renders them in its one-line message, so the CLI can show
``str(error)`` and nothing else.
"""
from __future__ import annotations

import os


class BmsdbError(Exception):
    """Base of every error bmsdb raises on purpose."""

    exit_code = 1

    def __init__(self, message: str, *, file: str | os.PathLike | None = None,
                 line: int | None = None, clip: str | None = None):
        self.message = message
        self.file = os.fspath(file) if file is not None else None
        self.line = line
        self.clip = clip
        super().__init__(self.__str__())

    def __str__(self) -> str:
        where = ""
        if self.file is not None:
            where = self.file if self.line is None else f"{self.file}:{self.line}"
        elif self.clip is not None:
            where = f"clip {self.clip}"
        return f"{where}: {self.message}" if where else self.message

    def to_dict(self) -> dict:
        return {"error": type(self).__name__, "message": self.message,
                "file": self.file, "line": self.line, "clip": self.clip}


class ParseError(BmsdbError):
    """A file is not valid ASF, AMC, BVH or metadata-sheet text."""

    exit_code = 2


class AsfError(ParseError):
    """An ASF skeleton file is malformed."""


class AmcError(ParseError):
    """An AMC motion file is malformed or does not fit its skeleton."""


class BvhError(ParseError):
    """A BVH motion file is malformed."""


class MetadataError(ParseError):
    """A metadata sheet (TSV) is malformed."""


class SkeletonError(BmsdbError):
    """A skeleton cannot do what was asked (missing bone, asymmetric axes...)."""

    exit_code = 2


class ParameterError(BmsdbError):
    """A parameter is out of range or inconsistent (joint set, weights...)."""

    exit_code = 2


class NotFoundError(BmsdbError):
    """A file, clip or archive that was named does not exist."""

    exit_code = 3


class StoreError(BmsdbError):
    """The archive (HDF5 files, catalogue, index) cannot be read or written."""

    exit_code = 4


class FormatVersionError(StoreError):
    """A stored file was written by a format version this bmsdb cannot read."""


class IntegrityError(StoreError):
    """Stored data does not match its recorded hash or catalogue row."""
