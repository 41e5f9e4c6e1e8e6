"""The CLI imports what a command needs when it runs: ``bmsdb --help``,
``bmsdb info CLIP`` and ``bmsdb ls`` start without faiss, alembic, numba, the
web stack (and, but for ``info``, HDF5; ``ls`` neither numpy nor SQLAlchemy). Asserted on what each imports, never
on time (bench/bench_cli.py measures the time).

Also what that rests on: every command is listed in cli.main.COMMANDS under
the module that defines it; the schema check that does not import alembic
agrees with alembic; the plain path that small AMC files take reads what the
compiled scan reads.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bmsdb
from bmsdb.io.amc import (_fast_body, _parse_header, _plain_body, _regular_body,
                          channel_layout, parse_amc)
from conftest import FIXTURES, ROOT

#: What none of the three commands may import, and what --help and ls may not either.
HEAVY = ("faiss", "alembic", "numba", "starlette", "uvicorn")
HEAVY_BUT_INFO = HEAVY + ("h5py",)


def imported(args: list[str], env=None) -> tuple[dict[str, list[str]], subprocess.CompletedProcess]:
    """Run ``bmsdb ARGS`` under ``python -X importtime``: ({top-level package:
    the chain of modules that imported it, outermost last}, the finished process)."""
    done = subprocess.run([sys.executable, "-X", "importtime", "-m", "bmsdb_cli", *args],
                          cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=120)
    entries = []   # (depth, module) in the order importtime prints them: children first
    for line in done.stderr.splitlines():
        found = re.match(r"import time:\s+\d+ \|\s+\d+ \|( *)(\S+)", line)
        if found:
            entries.append((len(found.group(1)) // 2, found.group(2)))
    chains = {}
    for at, (depth, module) in enumerate(entries):
        top = module.split(".")[0]
        if module != top or top in chains:
            continue
        chain, level = [module], depth
        for d, parent in entries[at + 1:]:
            if d < level:
                chain.append(parent)
                level = d
        chains[top] = chain
    return chains, done


def assert_none_of(forbidden, chains: dict[str, list[str]], what: str) -> None:
    found = {m: " <- ".join(chains[m]) for m in forbidden if m in chains}
    assert not found, f"{what} imports {found}"


@pytest.fixture(scope="module")
def small_archive(tmp_path_factory) -> Path:
    from bmsdb.archive import Archive
    store = tmp_path_factory.mktemp("startup") / "archive"
    with Archive.init(store) as archive:
        assert archive.ingest([FIXTURES / "07_01.amc", FIXTURES / "09_06.amc"]).ok
    return store


def test_help_imports_no_command_and_nothing_heavy():
    chains, done = imported(["--help"])
    assert done.returncode == 0, done.stderr[-2000:]
    from bmsdb_cli.main import COMMANDS
    assert all(name in done.stdout for name in COMMANDS)
    assert_none_of(HEAVY_BUT_INFO + ("bmsdb", "numpy", "sqlalchemy"), chains, "bmsdb --help")


def test_info_of_an_amc_file_imports_nothing_heavy():
    chains, done = imported(["info", str(FIXTURES / "07_01.amc")])
    assert done.returncode == 0, done.stderr[-2000:]
    assert re.search(r"^frames\s+316$", done.stdout, re.M), done.stdout
    assert_none_of(HEAVY, chains, "bmsdb info 07_01.amc")


def test_ls_imports_nothing_heavy(small_archive):
    chains, done = imported(["--store", str(small_archive), "ls"])
    assert done.returncode == 0, done.stderr[-2000:]
    assert "07_01" in done.stdout and "09_06" in done.stdout
    # a current SQLite catalogue is read with sqlite3 (tests/test_quick_listing.py)
    assert_none_of(HEAVY_BUT_INFO + ("numpy", "sqlalchemy"), chains, "bmsdb ls")


def test_ls_imports_neither_alembic_faiss_nor_the_web_stack(small_archive):
    """What the CLI and the store's schema check leave out today, whatever
    archive.py imports (the test above covers the rest)."""
    chains, done = imported(["--store", str(small_archive), "ls", "--json"])
    assert done.returncode == 0, done.stderr[-2000:]
    assert_none_of(("alembic", "faiss", "starlette", "uvicorn", "PIL", "rich"), chains, "bmsdb ls")


def test_every_command_is_listed_under_the_module_that_defines_it():
    from bmsdb_cli.main import COMMANDS, command_tree
    tree = command_tree()   # loading raises if a module defines a command not listed
    assert set(tree.commands) == set(COMMANDS)
    modules = {p.stem for p in (ROOT / "cli" / "commands").glob("*.py")} - {"__init__"}
    assert {module for module, _ in COMMANDS.values()} == modules
    for name, command in tree.commands.items():
        assert command.name == name and command.short_help == COMMANDS[name][1]


def test_a_command_runs_in_process_and_its_help_loads_it(capsys):
    from bmsdb_cli.main import main
    assert main(["mirror", "--help"]) == 0
    assert "--out" in capsys.readouterr().out
    assert main(["no-such-command"]) == 2


def test_schema_check_without_alembic_agrees_with_alembic(tmp_path):
    from alembic.runtime.migration import MigrationContext

    from bmsdb.errors import StoreError
    from bmsdb.store import migrate
    from bmsdb.store.catalogue import make_engine
    assert migrate.HEAD_REVISION == migrate.head_revision()
    engine = make_engine(f"sqlite:///{tmp_path / 'catalogue.sqlite'}")
    try:
        def alembic_says():
            with engine.connect() as conn:
                return MigrationContext.configure(conn).get_current_revision()
        assert migrate.current_revision(engine) is None is alembic_says()
        with pytest.raises(StoreError, match="no schema yet"):
            migrate.require_current(engine)
        migrate.upgrade(engine)
        assert migrate.current_revision(engine) == alembic_says() == migrate.HEAD_REVISION
        migrate.require_current(engine)
        migrate.downgrade(engine, "base")
        assert migrate.current_revision(engine) is None is alembic_says()
    finally:
        engine.dispose()


@pytest.mark.parametrize("path", sorted(FIXTURES.glob("*.amc")), ids=lambda p: p.stem)
def test_a_file_read_by_any_path_gives_the_same_motion(path):
    """The compiled scan, the regular-body reader (what a small file takes when
    numba is not loaded: ``bmsdb info``) and the plain parser read the same bits."""
    data = path.read_bytes()
    skeleton = bmsdb.read_asf(bmsdb.find_asf(path))
    layout = channel_layout(skeleton)
    _, offset, line = _parse_header(data, str(path))
    text = data[offset:].decode("utf-8")
    fast = _fast_body(data, offset, line, layout, str(path))
    regular = _regular_body(text, layout)
    plain = _plain_body(text, line, layout, skeleton, str(path))
    assert fast is not None and regular is not None   # every bundled file is regular
    for values, first in (fast, regular):
        assert values.dtype == plain[0].dtype and values.shape == plain[0].shape
        assert values.tobytes() == plain[0].tobytes() and first == plain[1]
    motion = parse_amc(data, skeleton, fast=False)
    assert motion.values.tobytes() == plain[0].tobytes() and motion.layout == layout


@pytest.mark.parametrize("edit", [
    lambda t: t.replace("\nlfemur", "\nlfemur_", 1),          # a bone it does not know
    lambda t: t.replace("\n2\n", "\n3\n", 1),                # frames out of sequence
    lambda t: t.replace("\nroot ", "\nroot 1 ", 1),            # a value too many
    lambda t: t.replace("\nroot ", "\nroot nan ", 1),          # not finite
    lambda t: t[: t.rindex("\nrtoes")],                       # the last frame cut short
    lambda t: t.replace("\nrtoes", "\nrtoes_a", 1) + "",       # irregular order
], ids=["unknown bone", "sequence", "count", "nan", "truncated", "irregular"])
def test_a_body_that_is_not_regular_is_left_to_the_plain_parser(edit):
    path = FIXTURES / "07_01.amc"
    skeleton = bmsdb.read_asf(bmsdb.find_asf(path))
    data = path.read_bytes()
    _, offset, line = _parse_header(data, str(path))
    text = edit(data[offset:].decode("utf-8"))
    assert _regular_body(text, channel_layout(skeleton)) is None


# ---- progress on stderr ---------------------------------------------------------------
class _Terminal(__import__("io").StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_is_drawn_on_a_terminal_with_rate_and_time_left_and_not_in_a_pipe():
    import io
    import time

    from bmsdb_cli.progress import progress_bar
    piped, terminal = io.StringIO(), _Terminal()
    for stream in (piped, terminal):
        with progress_bar("ingest", stream=stream) as progress:
            for done in range(1, 5):
                time.sleep(0.01)   # so that a rate can be measured
                progress(done, 4, f"clip_{done}.amc")
    assert piped.getvalue() == ""
    drawn = terminal.getvalue()
    assert "ingest" in drawn and "4/4" in drawn and "clip_4.amc" in drawn
    assert "elapsed" in drawn and "left" in drawn and "/s" in drawn
    quiet = _Terminal()
    with progress_bar("ingest", quiet=True, stream=quiet) as progress:
        progress(1, 2, "x")
    assert quiet.getvalue() == ""
