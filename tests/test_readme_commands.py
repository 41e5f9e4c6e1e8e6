"""Every command, subcommand, argument and option of ``bmsdb`` is in the
README's Commands section, on its command's line (as sqlite-utils checks its
documentation): a new option without a word in the README fails here."""
from __future__ import annotations

import re

import pytest

from conftest import ROOT


def commands_section() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    found = re.search(r"^## Commands\n(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert found, "README.md has no '## Commands' section"
    return found.group(1)


def readme_lines() -> dict[str, str]:
    """{command path ('' for bmsdb itself, 'query phrase', ...): its line}."""
    lines = {}
    for line in commands_section().splitlines():
        found = re.match(r"- `bmsdb((?: [a-z][a-z-]*)*)", line)
        if found:
            path = found.group(1).strip()
            assert path not in lines, f"two README lines for `bmsdb {path}`"
            lines[path] = line
    return lines


def leaf_commands():
    """(path, click command) of every command that runs, groups walked through."""
    from bmsdb_cli.main import command_tree

    def walk(group, prefix):
        for name, command in group.commands.items():
            path = f"{prefix} {name}".strip()
            if getattr(command, "commands", None) is not None:
                yield from walk(command, path)
            else:
                yield path, command
    return list(walk(command_tree(), ""))


def words_of(command) -> list[str]:
    """What the README must show of a command: each option's spellings
    (``-o``, ``--out``, ``--no-mirrored``) and each argument's name."""
    words = []
    for param in command.params:
        if param.param_type_name == "argument":
            words.append(param.name.upper())
        else:
            words += list(param.opts) + list(param.secondary_opts)
    return words


def mentions(line: str, word: str) -> bool:
    return re.search(rf"(?<![\w-]){re.escape(word)}(?![\w-])", line) is not None


LEAVES = leaf_commands()


@pytest.mark.parametrize("path,command", LEAVES, ids=[p for p, _ in LEAVES])
def test_every_command_and_its_options_are_on_its_readme_line(path, command):
    lines = readme_lines()
    assert path in lines, f"README's Commands section has no line `bmsdb {path} ...`"
    missing = [w for w in words_of(command) if not mentions(lines[path], w)]
    assert not missing, f"`bmsdb {path}`: {missing} not on its README line"


def test_the_global_options_and_help_are_on_the_first_line():
    from bmsdb_cli.main import command_tree
    line = readme_lines().get("")
    assert line is not None, "README's Commands section has no line `bmsdb [--store DIR] ...`"
    root = command_tree()
    missing = [w for w in words_of(root) + ["--help"] if not mentions(line, w)]
    assert not missing, f"global options {missing} not on the README's `bmsdb` line"


def test_the_readme_lists_no_command_that_is_not_there():
    groups = {p.rsplit(" ", 1)[0] for p, _ in LEAVES if " " in p}
    known = {p for p, _ in LEAVES} | groups | {""}
    assert set(readme_lines()) <= known, set(readme_lines()) - known
