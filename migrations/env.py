"""Alembic environment for the bmsdb catalogue.

bmsdb passes an open connection in ``config.attributes["connection"]``; the
alembic command line (developers) gives a URL in ``BMSDB_ALEMBIC_URL``.
"""
from __future__ import annotations

import os

from alembic import context

from bmsdb.store.catalogue import make_engine
from bmsdb.store.models import Base

config = context.config
target_metadata = Base.metadata


def _url() -> str:
    url = config.get_main_option("sqlalchemy.url") or os.environ.get("BMSDB_ALEMBIC_URL")
    if not url:
        raise RuntimeError("set BMSDB_ALEMBIC_URL to the catalogue database URL")
    return url


def _run(connection) -> None:
    context.configure(connection=connection, target_metadata=target_metadata,
                      compare_type=True,
                      # SQLite alters tables by copying them
                      render_as_batch=connection.dialect.name == "sqlite")
    with context.begin_transaction():
        context.run_migrations()


def run_offline() -> None:
    url = _url()
    context.configure(url=url, target_metadata=target_metadata, literal_binds=True,
                      render_as_batch=url.startswith("sqlite"))
    with context.begin_transaction():
        context.run_migrations()


def run_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    engine = make_engine(_url())  # the driver bmsdb itself would choose
    try:
        with engine.begin() as conn:
            _run(conn)
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_offline()
else:
    run_online()
