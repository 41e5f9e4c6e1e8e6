"""Shared helpers for the archive tests (no tests here): archives on SQLite or
on a fresh PostgreSQL schema, copies of the real fixtures, damaged inputs."""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from conftest import FIXTURES, ROOT

PG_URL = os.environ.get("BMSDB_TEST_PG_URL")
PG_SKIP = ("BMSDB_TEST_PG_URL is unset: the PostgreSQL catalogue tests are skipped "
           "(CI sets it; locally e.g. postgresql://postgres@127.0.0.1:5432/test)")
SHEET = FIXTURES / "cmu-mocap-index.tsv"
FIXTURE_CLIPS = ("05_11", "07_01", "09_06")
BMSDB = [sys.executable, "-c", "import sys; from bmsdb_cli.main import main; sys.exit(main())"]


def pg_schema_url(base_url: str, schema: str) -> str:
    """``base_url`` with every connection's search_path set to ``schema``."""
    from sqlalchemy.engine import make_url
    url = make_url(base_url).update_query_dict({"options": f"-csearch_path={schema}"})
    return url.render_as_string(hide_password=False)


@pytest.fixture
def pg_url():
    """A PostgreSQL URL on a schema of its own, dropped afterwards."""
    if not PG_URL:
        pytest.skip(PG_SKIP)
    from sqlalchemy import text

    from bmsdb.store.catalogue import make_engine
    schema = "bmsdb_test_" + uuid.uuid4().hex[:12]
    admin = make_engine(PG_URL)
    with admin.begin() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    try:
        yield pg_schema_url(PG_URL, schema)
    finally:
        with admin.begin() as conn:
            conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request):
    """None (SQLite in the archive folder) or a fresh PostgreSQL schema's URL."""
    if request.param == "sqlite":
        return None
    return request.getfixturevalue("pg_url")


def copy_fixtures(target: Path, clips=FIXTURE_CLIPS) -> Path:
    """The named fixture clips and their ASFs, copied into ``target``."""
    target.mkdir(parents=True, exist_ok=True)
    for name in clips:
        shutil.copy(FIXTURES / f"{name}.amc", target)
        subject = name.split("_")[0]
        shutil.copy(FIXTURES / f"{subject}.asf", target)
    return target


def distinct_copies(source: str, target: Path, count: int, first_trial: int = 50) -> list[Path]:
    """``count`` copies of a fixture clip under new CMU names, each with its own
    bytes (a comment line), so each is a new clip to the archive."""
    target.mkdir(parents=True, exist_ok=True)
    subject = source.split("_")[0]
    shutil.copy(FIXTURES / f"{subject}.asf", target)
    data = (FIXTURES / f"{source}.amc").read_bytes()
    out = []
    for k in range(count):
        path = target / f"{subject}_{first_trial + k:02d}.amc"
        path.write_bytes(f"# copy {k} of {source}\n".encode() + data)
        out.append(path)
    return out


def damage_line(source: Path, target: Path, line: int, transform) -> Path:
    """A copy of ``source`` with 1-based ``line`` replaced by ``transform(line)``
    (None drops everything from that line on)."""
    lines = source.read_text().splitlines(keepends=True)
    replaced = transform(lines[line - 1])
    lines = lines[:line - 1] if replaced is None else (
        lines[:line - 1] + [replaced] + lines[line:])
    target.write_text("".join(lines))
    return target


def folder_digest(root: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under ``root``."""
    out = {}
    for path in sorted(root.rglob("*")):
        if path.is_file():
            out[path.relative_to(root).as_posix()] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def run_cli(*args, store=None, check=False, **kwargs) -> subprocess.CompletedProcess:
    """``bmsdb ARGS`` in a subprocess (as a user runs it)."""
    command = list(BMSDB) + (["--store", os.fspath(store)] if store is not None else [])
    result = subprocess.run(command + [os.fspath(a) for a in args], capture_output=True,
                            text=True, cwd=ROOT, **kwargs)
    if check and result.returncode != 0:
        raise AssertionError(f"bmsdb {' '.join(map(str, args))} exited {result.returncode}:\n"
                             f"{result.stdout}\n{result.stderr}")
    return result
