"""``bmsdb init``: create an archive folder and migrate its catalogue."""
from __future__ import annotations

from typing import Optional

import typer

from bmsdb.store.folder import QUATERNION_STORAGE

from ..main import store_of
from ..output import JSON_OPTION, print_fields, print_json


def register(app: typer.Typer) -> None:
    app.command("init")(init)


def init(ctx: typer.Context,
         db: Optional[str] = typer.Option(
             None, "--db", help="Catalogue database URL, e.g. postgresql://user@host/db "
                                "(default: SQLite inside the archive folder)."),
         quaternions: str = typer.Option(
             "none", "--quaternions",
             help=f"How clip files keep quaternions: {', '.join(QUATERNION_STORAGE)} "
                  "(none: recomputed exactly from the AMC values; smallest archive)."),
         json: bool = JSON_OPTION):
    """Create the archive (--store DIR, default ./bmsdb-archive) and migrate its catalogue."""
    from bmsdb.archive import Archive
    with Archive.init(store_of(ctx), db_url=db, quaternions=quaternions) as archive:
        info = archive.info()
    if json:
        print_json(info)
    else:
        print_fields(list(info.items()))
