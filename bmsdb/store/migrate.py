"""Alembic migrations of the catalogue, run from Python (no alembic.ini needed).

The migration scripts live in the ``bmsdb.migrations`` package (``migrations/``
in the source tree), so they are found the same way from a checkout, an
editable install or a wheel.

Opening an archive only checks that its catalogue is at :data:`HEAD_REVISION`,
by reading alembic's version table with SQLAlchemy: alembic itself (0.1-0.2 s
to import) is imported only to migrate, or to explain a revision that is not
the head.
"""
from __future__ import annotations

import importlib
from pathlib import Path

from sqlalchemy import inspect, text
from sqlalchemy.engine import Engine

from ..errors import FormatVersionError, StoreError
from ..versions import CATALOGUE_REVISION

#: The newest script in migrations/versions/ (a test checks that it is the
#: head alembic finds there): a new migration changes it.
HEAD_REVISION = CATALOGUE_REVISION
#: The table where alembic keeps the revision of a database.
VERSION_TABLE = "alembic_version"


def migrations_dir() -> Path:
    package = importlib.import_module("bmsdb.migrations")
    return Path(package.__file__).resolve().parent


def alembic_config(connection=None):
    """An alembic Config for the bundled scripts; ``connection`` is the one env.py uses."""
    from alembic.config import Config
    config = Config()
    config.set_main_option("script_location", str(migrations_dir()))
    if connection is not None:
        config.attributes["connection"] = connection
    return config


def head_revision() -> str:
    """The head revision of the bundled scripts, as alembic finds it."""
    from alembic.script import ScriptDirectory
    return ScriptDirectory.from_config(alembic_config()).get_current_head()


def known_revisions() -> set[str]:
    from alembic.script import ScriptDirectory
    return {s.revision for s in ScriptDirectory.from_config(alembic_config()).walk_revisions()}


def current_revision(engine: Engine) -> str | None:
    """The revision alembic recorded in the database (None before the first migration)."""
    with engine.connect() as conn:
        if not inspect(conn).has_table(VERSION_TABLE):
            return None
        rows = conn.execute(text(f"SELECT version_num FROM {VERSION_TABLE}")).scalars().all()
    if len(rows) > 1:
        raise StoreError(f"the catalogue records several revisions {sorted(rows)}; "
                         "bmsdb keeps one line of migrations")
    return rows[0] if rows else None


def upgrade(engine: Engine, revision: str = "head") -> None:
    from alembic import command
    with engine.begin() as conn:
        command.upgrade(alembic_config(conn), revision)


def downgrade(engine: Engine, revision: str) -> None:
    from alembic import command
    with engine.begin() as conn:
        command.downgrade(alembic_config(conn), revision)


def schema_drift(engine: Engine) -> list:
    """Differences between the models and the migrated database (empty when none)."""
    from alembic.autogenerate import compare_metadata
    from alembic.runtime.migration import MigrationContext

    from .models import Base
    with engine.connect() as conn:
        context = MigrationContext.configure(conn, opts={"compare_type": True})
        return compare_metadata(context, Base.metadata)


def require_current(engine: Engine) -> None:
    """Refuse a catalogue that is not at this bmsdb's head revision."""
    current = current_revision(engine)
    if current == HEAD_REVISION:
        return
    head = head_revision()
    if current is None:
        raise StoreError("the catalogue has no schema yet: run `bmsdb --store DIR init`")
    if current not in known_revisions():
        raise FormatVersionError(f"the catalogue is at revision {current}, newer than this "
                                 f"bmsdb knows (head {head}): upgrade bmsdb")
    raise StoreError(f"the catalogue is at revision {current}, this bmsdb needs {head}: "
                     "run `bmsdb --store DIR init` to migrate it")
