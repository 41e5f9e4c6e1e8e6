"""Alembic migrations of the bmsdb catalogue (installed as ``bmsdb.migrations``).

Run them with :func:`bmsdb.store.migrate.upgrade` or ``bmsdb init``. To write a
new revision after changing ``bmsdb/store/models.py``::

    BMSDB_ALEMBIC_URL=sqlite:////tmp/scratch.sqlite \\
        .venv/bin/alembic -c migrations/alembic.ini upgrade head
    BMSDB_ALEMBIC_URL=sqlite:////tmp/scratch.sqlite \\
        .venv/bin/alembic -c migrations/alembic.ini revision --autogenerate -m "what changed"

then read and fix the generated script (it must run on SQLite and PostgreSQL).
"""
