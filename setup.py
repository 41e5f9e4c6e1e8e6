"""The packages, found: bmsdb/ and everything under it, cli/ installed as
bmsdb_cli and migrations/ as bmsdb.migrations (pyproject.toml's packages.find
cannot install a folder under another name; the rest is in pyproject.toml)."""
from setuptools import find_namespace_packages, setup


def found(folder: str, name: str) -> list[str]:
    """``name`` and every package under ``folder``, named below ``name``."""
    return [name] + [f"{name}.{p}" for p in find_namespace_packages(folder,
                                                                     exclude=["*__pycache__*"])]


setup(packages=found("bmsdb", "bmsdb") + found("cli", "bmsdb_cli")
      + found("migrations", "bmsdb.migrations"))
