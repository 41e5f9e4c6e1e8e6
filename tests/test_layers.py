"""The layers of bmsdb, and a check that no module imports a higher one — at the
top of a file or inside a function (DESIGN.md §5). The README's layout section
lists the same layers."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "bmsdb"

#: Low to high. A module may import its own layer and lower ones only.
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("base", ("bmsdb.errors", "bmsdb.plain", "bmsdb.versions", "bmsdb.rotations", "bmsdb._phrase_kernel",
              "bmsdb._quat_kernel", "bmsdb._pose_kernel", "bmsdb._motif_kernel",
              "bmsdb._pairwise", "bmsdb._novelty_kernel", "bmsdb._decimal_kernel",
              "bmsdb._planar_kernel", "bmsdb._kernel_cache")),
    ("model", ("bmsdb.skeleton", "bmsdb.motion", "bmsdb.rig")),
    ("kinematics", ("bmsdb.kinematics",)),
    ("sources", ("bmsdb.io",)),
    ("clip", ("bmsdb.clip",)),
    ("analysis", ("bmsdb.spectra", "bmsdb.motifs", "bmsdb.segmentation", "bmsdb.splice",
                  "bmsdb.retarget",
                  "bmsdb.picture", "bmsdb.compose", "bmsdb.motion_graph", "bmsdb.symmetry",
                  "bmsdb.features", "bmsdb.matching", "bmsdb.live_spectra", "bmsdb.report",
                  "bmsdb.poses", "bmsdb.recurrence", "bmsdb.families")),
    ("store and index", ("bmsdb.store", "bmsdb.index")),
    ("search", ("bmsdb.query",)),
    ("archive", ("bmsdb.archive", "bmsdb.resolve", "bmsdb.retrieval", "bmsdb.graphs",
                 "bmsdb.discovery",
                 "bmsdb.live", "bmsdb.listing")),
    ("fronts", ("bmsdb.web",)),
]
#: The package's __init__ re-exports the public names of the layers it needs.
EXEMPT = {"bmsdb"}


def layer_of(module: str) -> int | None:
    best = None
    for rank, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if module == prefix or module.startswith(prefix + "."):
                if best is None or len(prefix) > best[1]:
                    best = (rank, len(prefix))
    return None if best is None else best[0]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path, module: str):
    """Every module a file imports, wherever the import statement stands."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if node.module is None and node.level:
                for alias in node.names:  # "from . import x" imports the submodule x
                    yield node.lineno, f"{target}.{alias.name}"
            else:
                yield node.lineno, target


def all_modules():
    return sorted(p for p in PACKAGE.rglob("*.py") if "static" not in p.parts)


def test_every_module_has_a_layer():
    unplaced = [module_name(p) for p in all_modules()
                if module_name(p) not in EXEMPT and layer_of(module_name(p)) is None]
    assert not unplaced, f"modules in no layer of tests/test_layers.py: {unplaced}"


@pytest.mark.parametrize("path", all_modules(), ids=lambda p: module_name(p))
def test_no_module_imports_a_higher_layer(path):
    module = module_name(path)
    if module in EXEMPT:
        return
    own = layer_of(module)
    wrong = []
    for line, target in imports_of(path, module):
        if not target.startswith("bmsdb"):
            continue
        if target == "bmsdb":
            wrong.append(f"line {line}: imports the package bmsdb itself")
            continue
        rank = layer_of(target)
        if rank is not None and rank > own:
            wrong.append(f"line {line}: {target} ({LAYERS[rank][0]}) from {LAYERS[own][0]}")
    assert not wrong, f"{module} imports upwards:\n" + "\n".join(wrong)


def test_the_check_finds_an_upward_import(tmp_path):
    """The test itself can fail: a model module importing the archive is caught."""
    fake = PACKAGE / "skeleton.py"
    source = tmp_path / "skeleton.py"
    source.write_text("def f():\n    from .archive import Archive\n")
    found = list(imports_of(source, "bmsdb.skeleton"))
    assert found == [(2, "bmsdb.archive")]
    assert layer_of("bmsdb.archive") > layer_of(module_name(fake))
