"""Alembic migrations of the catalogue, run from Python (no alembic.ini needed).

The migration scripts live in the ``bmsdb.migrations`` package (``migrations/``
in the source tree), so they are found the same way from a checkout, an
editable install or a wheel.
"""
from __future__ import annotations

import importlib
from pathlib import Path

from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy.engine import Engine

from ..errors import FormatVersionError, StoreError
from .models import Base


def migrations_dir() -> Path:
    package = importlib.import_module("bmsdb.migrations")
    return Path(package.__file__).resolve().parent


def alembic_config(connection=None) -> Config:
    """An alembic Config for the bundled scripts; ``connection`` is the one env.py uses."""
    config = Config()
    config.set_main_option("script_location", str(migrations_dir()))
    if connection is not None:
        config.attributes["connection"] = connection
    return config


def head_revision() -> str:
    return ScriptDirectory.from_config(alembic_config()).get_current_head()


def known_revisions() -> set[str]:
    return {s.revision for s in ScriptDirectory.from_config(alembic_config()).walk_revisions()}


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def upgrade(engine: Engine, revision: str = "head") -> None:
    with engine.begin() as conn:
        command.upgrade(alembic_config(conn), revision)


def downgrade(engine: Engine, revision: str) -> None:
    with engine.begin() as conn:
        command.downgrade(alembic_config(conn), revision)


def schema_drift(engine: Engine) -> list:
    """Differences between the models and the migrated database (empty when none)."""
    with engine.connect() as conn:
        context = MigrationContext.configure(conn, opts={"compare_type": True})
        return compare_metadata(context, Base.metadata)


def require_current(engine: Engine) -> None:
    """Refuse a catalogue that is not at this bmsdb's head revision."""
    current = current_revision(engine)
    head = head_revision()
    if current == head:
        return
    if current is None:
        raise StoreError("the catalogue has no schema yet: run `bmsdb --store DIR init`")
    if current not in known_revisions():
        raise FormatVersionError(f"the catalogue is at revision {current}, newer than this "
                                 f"bmsdb knows (head {head}): upgrade bmsdb")
    raise StoreError(f"the catalogue is at revision {current}, this bmsdb needs {head}: "
                     "run `bmsdb --store DIR init` to migrate it")
