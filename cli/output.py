"""Rendering for the CLI: JSON for scripts, aligned tables for people."""
from __future__ import annotations

import json
import sys

import typer

#: The ``--json`` option of the commands that print a result.
JSON_OPTION = typer.Option(False, "--json", help="Print JSON.")


def print_json(data) -> None:
    """One JSON document on stdout (NaN/inf become null)."""
    from bmsdb.plain import to_plain   # numpy: imported by the commands that have arrays
    sys.stdout.write(json.dumps(to_plain(data, nan_as_none=True), indent=2, ensure_ascii=False) + "\n")


def print_table(rows: list[dict], columns: list[str] | None = None) -> None:
    """An aligned text table of dict rows."""
    if not rows:
        print("(nothing)")
        return
    columns = columns or list(rows[0])
    text = [[_cell(r.get(c)) for c in columns] for r in rows]
    widths = [max(len(c), *(len(t[i]) for t in text)) for i, c in enumerate(columns)]
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths)).rstrip())
    for t in text:
        print("  ".join(v.ljust(w) for v, w in zip(t, widths)).rstrip())


def print_fields(pairs: list[tuple[str, object]]) -> None:
    """``key  value`` lines, keys aligned."""
    width = max(len(k) for k, _ in pairs)
    for k, v in pairs:
        print(f"{k.ljust(width)}  {_cell(v)}")


def _cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return ", ".join(_cell(v) for v in value)
    return str(value)
