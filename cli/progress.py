"""A progress bar on stderr for long library work (the library takes a callback)."""
from __future__ import annotations

import sys
import time
from contextlib import contextmanager


@contextmanager
def progress_bar(label: str, quiet: bool = False, stream=None):
    """Yields ``progress(done, total, item)``; draws ``label [####    ] 3/10 item``
    on stderr when it is a terminal (one line per 10% otherwise), nothing if quiet."""
    stream = stream or sys.stderr
    tty = hasattr(stream, "isatty") and stream.isatty()
    state = {"last": -1, "started": time.monotonic(), "drawn": False}

    def progress(done: int, total: int, item: str = "") -> None:
        if quiet or total <= 0:
            return
        if tty:
            width = 30
            filled = int(width * done / total)
            stream.write(f"\r{label} [{'#' * filled}{' ' * (width - filled)}] {done}/{total} "
                         f"{str(item)[:30]:<30}")
            stream.flush()
            state["drawn"] = True
        else:
            tenth = int(10 * done / total)
            if tenth != state["last"]:
                state["last"] = tenth
                stream.write(f"{label}: {done}/{total}\n")

    try:
        yield progress
    finally:
        if state["drawn"]:
            stream.write(f"\r{label}: done in {time.monotonic() - state['started']:.1f} s"
                         f"{' ' * 50}\n")
