"""Catalogue migrations: up, down and up again on SQLite and PostgreSQL, no drift
between models and migrations, migrations that run from an installed wheel, and
the first archive format still opening."""
from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import textwrap

from sqlalchemy import inspect

import bmsdb
from bmsdb.archive import Archive
from bmsdb.store import migrate
from bmsdb.store.catalogue import make_engine
from bmsdb.store.models import Base
from conftest import FIXTURES, ROOT
from test_archive_support import folder_digest, pg_url, same_bits  # noqa: F401

TABLES = {"archive_info", "subjects", "skeletons", "clips", "segments", "motif_labels",
          "descriptors", "symmetry", "discovery_runs", "families", "family_members"}
HEAD = "0004"


def tables(engine) -> set[str]:
    return set(inspect(engine).get_table_names()) - {"alembic_version"}


def up_down_up(url: str) -> None:
    engine = make_engine(url)
    try:
        assert tables(engine) == set()
        migrate.upgrade(engine)
        assert tables(engine) == TABLES == set(Base.metadata.tables)
        assert migrate.current_revision(engine) == migrate.head_revision() == HEAD
        migrate.downgrade(engine, "base")
        assert tables(engine) == set() and migrate.current_revision(engine) is None
        migrate.upgrade(engine)
        assert migrate.current_revision(engine) == HEAD
        assert migrate.schema_drift(engine) == []  # what `alembic check` checks
    finally:
        engine.dispose()


def test_up_down_up_without_drift_on_sqlite(tmp_path):
    up_down_up(f"sqlite:///{tmp_path / 'c.sqlite'}")


def test_up_down_up_without_drift_on_postgresql(pg_url):  # noqa: F811
    up_down_up(pg_url)


def test_sqlite_ids_are_never_reused(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'c.sqlite'}")
    migrate.upgrade(engine)
    with engine.begin() as conn:
        sql = conn.exec_driver_sql("SELECT sql FROM sqlite_master WHERE name='descriptors'")
        assert "AUTOINCREMENT" in sql.scalar()
    engine.dispose()


def test_migrations_run_from_an_installed_wheel(tmp_path):
    source = tmp_path / "src"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(
        ".venv", ".git", "build", "dist", "*.egg-info", "__pycache__", "demo-out",
        "bmsdb-archive", ".pytest_cache", ".hypothesis", "fixtures", "bench", "tests"))
    wheels = tmp_path / "wheels"
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                            "-w", str(wheels), str(source)], capture_output=True, text=True)
    assert built.returncode == 0, built.stdout + built.stderr
    (wheel,) = wheels.glob("bmsdb-*.whl")
    installed = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(installed), str(wheel)], check=True, capture_output=True)
    # -S: no site-packages processing, so the editable install of this checkout is
    # out of sight; the dependencies come from the venv's site-packages directory.
    script = textwrap.dedent(f"""
        import sys
        sys.path[:0] = [{str(installed)!r}, {sysconfig.get_paths()['purelib']!r}]
        import bmsdb, bmsdb.migrations
        assert bmsdb.__file__.startswith({str(installed)!r}), bmsdb.__file__
        from bmsdb.archive import Archive
        with Archive.init({str(tmp_path / 'archive')!r}) as archive:
            report = archive.ingest([{str(FIXTURES / '09_06.amc')!r}])
            assert report.ok, report.failed
            print(archive.info()["schema_revision"], len(archive.list_clips()),
                  bmsdb.migrations.__file__)
    """)
    ran = subprocess.run([sys.executable, "-S", "-c", script], capture_output=True, text=True,
                         cwd=tmp_path)
    assert ran.returncode == 0, ran.stderr
    revision, clips, where = ran.stdout.split()
    assert (revision, clips) == (HEAD, "1") and where.startswith(str(installed))


def test_the_first_archive_still_opens_and_reads(tmp_path):
    kept = ROOT / "fixtures" / "archive-v1"
    before = folder_digest(kept)
    root = tmp_path / "archive-v1"
    shutil.copytree(kept, root)
    with Archive.open(root) as archive:
        assert [c["name"] for c in archive.list_clips()] == ["09_06"]
        clip = archive.load_clip("09_06")
        original = bmsdb.read_clip(FIXTURES / "09_06.amc", meta=FIXTURES / "cmu-mocap-index.tsv")
        assert same_bits(clip.motion.values, original.motion.values)
        assert same_bits(clip.quaternions, original.quaternions)
        assert clip.fps == 120.0 and clip.metadata["description"] == "run"
        derived = archive.get_derived("09_06", "example",
                                      {"made_by": "archive format 1", "step": 10})
        assert derived["frames"].tolist() == list(range(0, 141, 10))
        # made before motifs, indexes and stored spectra existed: check says so, repair adds them
        first = archive.check()
        assert {p.kind for p in first.problems} == {"missing-motifs", "stale-index",
                                                    "missing-spectra"}
        assert archive.check(repair=True).ok and archive.check().ok
    assert folder_digest(kept) == before
