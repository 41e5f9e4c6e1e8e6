"""Shared helpers for reading text formats with errors that name file and line."""
from __future__ import annotations

import math
import os

from ..errors import NotFoundError, ParseError

#: Refuse files larger than this before reading them (an AMC hour is ~300 MB).
MAX_FILE_BYTES = 2 * 1024 ** 3

_CONTROL = bytes(b for b in range(32) if b not in (9, 10, 13)) + b"\x7f"


def read_bytes(path, kind: str, error: type[ParseError]) -> bytes:
    """Read a whole file, mapping OS failures to bmsdb errors naming the file."""
    path = os.fspath(path)
    if os.path.isdir(path):
        raise error(f"is a folder, not an {kind} file", file=path)
    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise error(f"file of {size} bytes is too large for an {kind} file", file=path)
        with open(path, "rb") as fh:
            return fh.read()
    except FileNotFoundError:
        raise NotFoundError(f"no such {kind} file", file=path) from None
    except OSError as exc:
        raise error(f"cannot read {kind} file: {exc.strerror}", file=path) from None


def decode_text(data: bytes, path, kind: str, error: type[ParseError]) -> str:
    """Decode ASCII/UTF-8 text, refusing binary data with the line it starts on.

    Comments written by old capture software may be latin-1, so undecodable bytes
    are read as latin-1 when the file holds no control characters.
    """
    bad = first_control_byte(data)
    if bad is not None:
        line = data.count(b"\n", 0, bad) + 1
        raise error(f"binary data (byte 0x{data[bad]:02x} at offset {bad}): "
                    f"not an {kind} text file", file=path, line=line)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def first_control_byte(data: bytes) -> int | None:
    """Offset of the first byte that no text file holds, or None."""
    # translate() deletes in C; only when something was deleted do we look further.
    if len(data.translate(None, _CONTROL)) == len(data):
        return None
    return min(i for i in (data.find(bytes([b])) for b in _CONTROL) if i >= 0)


def parse_float(token: str, path, line: int, error: type[ParseError], what: str,
                allow_inf: bool = False) -> float:
    """float(token) or a ParseError naming file, line and what the number was."""
    try:
        value = float(token)
    except ValueError:
        raise error(f"{what}: {token[:40]!r} is not a number", file=path, line=line) from None
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise error(f"{what}: {token[:40]!r} is not a finite number", file=path, line=line)
    return value
