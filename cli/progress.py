"""Progress of long library work on stderr, drawn by ``rich.progress`` (the
library takes a ``progress(done, total, item)`` callback and never prints)."""
from __future__ import annotations

import sys
from contextlib import contextmanager


@contextmanager
def progress_bar(label: str, quiet: bool = False, stream=None):
    """Yields ``progress(done, total, item)``: a bar with count, rate, elapsed
    and remaining time, and the current item, on ``stream`` (stderr) when it is
    a terminal; nothing when it is not (a pipe, a log file) or when ``quiet``."""
    stream = stream or sys.stderr
    if quiet or not (hasattr(stream, "isatty") and stream.isatty()):
        yield _ignore
        return
    # imported here: rich.progress takes a tenth of a second, and a pipe needs none of it
    from rich.console import Console
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("elapsed,"),
               TimeRemainingColumn(), TextColumn("left"),
               TextColumn("{task.fields[item]}", style="dim"))
    with Progress(*columns, console=Console(file=stream), transient=False) as bar:
        task = bar.add_task(label, total=None, rate="", item="")

        def progress(done: int, total: int, item: str = "") -> None:
            bar.update(task, completed=done, total=max(total, 1), item=str(item)[:40])
            speed = bar.tasks[0].speed   # items per second over rich's recent window
            bar.update(task, rate=f"{speed:.3g}/s" if speed else "")

        yield progress


def _ignore(done: int, total: int, item: str = "") -> None:
    """The progress callback when nothing is drawn."""
