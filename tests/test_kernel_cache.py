"""numba's cache and a kernel that compiles in another module's: numba alone
keeps the old machine code when only that other module changes (shown here),
and bmsdb._kernel_cache.renew_stale makes it compile again."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import bmsdb._motif_kernel
import bmsdb.live_spectra
import bmsdb._novelty_kernel
import bmsdb.io._bvh_scan
from bmsdb._kernel_cache import renew_stale

ROOT = Path(__file__).resolve().parent.parent

DEPENDENCY = """
from numba import njit

@njit(cache=True)
def step(x):
    return x + {step}
"""

USER = """
from numba import njit

from . import dep
from .dep import step
{guard}

@njit(cache=True)
def scaled(x):
    return step(x) * 10
"""


def _package(tmp_path: Path, guard: bool) -> Path:
    pkg = tmp_path / ("guarded" if guard else "plain")
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "dep.py").write_text(DEPENDENCY.format(step=1))
    line = "from bmsdb._kernel_cache import renew_stale\nrenew_stale(__file__, dep.__file__)"
    (pkg / "user.py").write_text(USER.format(guard=line if guard else ""))
    return pkg


def _scaled_one(pkg: Path) -> int:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.fspath(pkg.parent), os.fspath(ROOT)])}
    out = subprocess.run([sys.executable, "-c", f"from {pkg.name}.user import scaled; print(scaled(1))"],
                         capture_output=True, text=True, env=env, check=True)
    return int(out.stdout)


def _change_step(pkg: Path, step: int) -> None:
    """An edit of dep.py after the caches were written: they are dated 5 s before
    it, whatever the file system's clock grain."""
    dep = pkg / "dep.py"
    dep.write_text(DEPENDENCY.format(step=step))
    edited = dep.stat().st_mtime
    for cache in (pkg / "__pycache__").glob("*.nb[ic]"):
        os.utime(cache, (edited - 5, edited - 5))


def test_a_changed_dependency_recompiles_the_kernel_that_calls_it(tmp_path):
    plain, guarded = _package(tmp_path, guard=False), _package(tmp_path, guard=True)
    assert _scaled_one(plain) == 20 and _scaled_one(guarded) == 20      # compiled, cached
    assert list((guarded / "__pycache__").glob("user.*.nbc"))
    _change_step(plain, 2)
    _change_step(guarded, 2)
    assert _scaled_one(plain) == 20       # numba alone: the old step, from its cache
    assert _scaled_one(guarded) == 30     # renewed
    assert _scaled_one(guarded) == 30     # and cached again, now newer than dep.py
    assert renew_stale(os.fspath(guarded / "user.py"), os.fspath(guarded / "dep.py")) == []


def test_only_the_modules_own_cache_files_older_than_the_dependency_go(tmp_path):
    (tmp_path / "__pycache__").mkdir()
    dep = tmp_path / "dep.py"
    dep.write_text("")
    names = ["user.f-3.py311.nbi", "user.f-3.py311.1.nbc", "user_other.g-1.py311.nbi",
             "dep.h-2.py311.nbi", "user.cpython-311.pyc"]
    for name in names:
        path = tmp_path / "__pycache__" / name
        path.write_text("")
        os.utime(path, (dep.stat().st_mtime - 10,) * 2)
    fresh = tmp_path / "__pycache__" / "user.k-9.py311.nbi"
    fresh.write_text("")
    os.utime(fresh, (dep.stat().st_mtime + 10,) * 2)
    deleted = renew_stale(os.fspath(tmp_path / "user.py"), os.fspath(dep))
    assert sorted(p.name for p in deleted) == ["user.f-3.py311.1.nbc", "user.f-3.py311.nbi"]
    assert sorted(p.name for p in (tmp_path / "__pycache__").iterdir()) == sorted(
        ["user_other.g-1.py311.nbi", "dep.h-2.py311.nbi", "user.cpython-311.pyc", fresh.name])
    assert renew_stale(os.fspath(tmp_path / "user.py"), os.fspath(tmp_path / "missing.py")) == []


def test_bmsdbs_kernels_that_compile_in_another_modules_are_guarded():
    """Every module whose compiled functions call another module's renews its cache."""
    for module, dependency in ((bmsdb._motif_kernel, "_pairwise"),
                               (bmsdb._novelty_kernel, "_pairwise"),
                               (bmsdb.io._bvh_scan, "_amc_scan"),
                               (bmsdb.live_spectra, "spectra_kernels")):
        text = Path(module.__file__).read_text()
        assert f"renew_stale(__file__, {dependency}.__file__)" in text, module.__name__
    for path in sorted((ROOT / "bmsdb").rglob("*.py")):
        text = path.read_text()
        if "njit" in text and "renew_stale(" not in text:
            # no compiled function of another bmsdb module is imported here
            imported = [line for line in text.splitlines() if line.startswith("from .")
                        and ("kernel" in line or "_pairwise" in line or "_scan" in line)]
            assert not imported, (path, imported)
