"""The ``bmsdb`` command: global options, command registration, and the one
place where library errors become messages and exit codes.

Commands are loaded when they run: ``bmsdb --help`` lists them from
:data:`COMMANDS` without importing their modules, and ``bmsdb ls`` imports
only the module that defines ``ls`` (the library's numerics, faiss, HDF5 and
the web stack each cost a large part of a second to import).
"""
from __future__ import annotations

import importlib
import os
import sys
from typing import Optional

import typer
from typer.core import TyperCommand, TyperGroup

try:  # typer >= 0.22 carries its own click; older ones use the click package
    from typer._click.exceptions import ClickException as _ClickException
except ImportError:  # pragma: no cover - depends on the typer release
    from click.exceptions import ClickException as _ClickException
USAGE_ERRORS = (_ClickException,)

#: Every command: its name -> (the module in cli/commands/ whose ``register(app)``
#: defines it, the line ``bmsdb --help`` shows for it). A new command goes into a
#: module there and into this table, in the order of the help listing.
COMMANDS = {
    "info": ("clipinfo", "Frames, frame rate, duration, joints and bones of a clip."),
    "mirror": ("clipinfo", "Write the mirror image of a clip as an AMC file."),
    "motifs": ("motifs", "Segment a clip into phrases and list its motifs."),
    "init": ("init", "Create the archive and migrate its catalogue."),
    "ingest": ("archive", "Ingest AMC clips into the archive."),
    "ls": ("archive", "List the clips in the archive."),
    "show": ("archive", "Everything the archive knows about one clip."),
    "rm": ("archive", "Remove a clip from the archive."),
    "export": ("archive", "Write an archived clip back out as an AMC file."),
    "check": ("archive", "Check that catalogue and clip files agree (--repair fixes)."),
    "spectrum": ("spectrum", "Draw the bilateral motion spectrum of a clip (or two) as a PNG."),
    "query": ("retrieval", "Search the archive: phrases, motifs, similar clips."),
    "index": ("retrieval", "The archive's faiss indexes (a cache of the clip files)."),
    "cross": ("retrieval", "The bilateral cross-spectrum of two clips as a PNG."),
    "splice": ("splice", "Splice points between two clips."),
    "graph": ("splice", "Motion graphs: build, show, and walk them."),
    "serve": ("serve", "Browse the archive in a web browser."),
    "discover": ("discover", "Find the phrases that recur across the archive, as families."),
    "families": ("discover", "The families of recurring phrases: ls and show."),
    "symmetry": ("symmetry", "How symmetric a walk is, body part by body part."),
    "live": ("live", "Analyse a live stream (TCP, stdin or a replay): spectrum rows and motif events."),
}


class LazyGroup(TyperGroup):
    """The top-level group: commands listed from COMMANDS, each module imported
    only when one of its commands is resolved to run (or to show its help)."""

    def list_commands(self, ctx) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx, cmd_name: str):
        """A listing stand-in (name and one line) until the command is loaded."""
        if cmd_name in self.commands or cmd_name not in COMMANDS:
            return self.commands.get(cmd_name)
        return _Listed(cmd_name, COMMANDS[cmd_name][1], self)

    def resolve_command(self, ctx, args):
        if args and args[0] in COMMANDS:
            self.load(args[0])
        return super().resolve_command(ctx, args)

    def load(self, cmd_name: str):
        """The real click command of ``cmd_name``, its module imported and its
        commands added to this group."""
        if cmd_name not in self.commands:
            module, _ = COMMANDS[cmd_name]
            registry = typer.Typer()
            importlib.import_module(f"bmsdb_cli.commands.{module}").register(registry)
            loaded = typer.main.get_group(registry).commands
            unlisted = sorted(set(loaded) - {n for n, (m, _) in COMMANDS.items() if m == module})
            if unlisted:
                raise RuntimeError(f"cli/commands/{module}.py defines {unlisted}: "
                                   "add them to COMMANDS in cli/main.py")
            for name, command in loaded.items():
                command.short_help = COMMANDS[name][1]
                self.commands[name] = command
        return self.commands[cmd_name]

    def load_all(self) -> "LazyGroup":
        """Every command loaded (for walking the whole tree, e.g. in tests)."""
        for name in COMMANDS:
            self.load(name)
        return self


class _Listed(TyperCommand):
    """What the help listing needs of a command not yet loaded; anything else
    (running it, its own help) loads the real one."""

    def __init__(self, name: str, summary: str, group: LazyGroup):
        super().__init__(name, short_help=summary, help=summary)
        self._group = group

    def make_context(self, info_name, args, parent=None, **extra):
        return self._group.load(self.name).make_context(info_name, args, parent=parent, **extra)


app = typer.Typer(
    name="bmsdb",
    cls=LazyGroup,
    help="A motion-capture database indexed by the bilateral motion spectrum.\n\n"
         "CLIP arguments are AMC files (the ASF is found beside them by CMU naming) "
         "or, with an archive, clip names.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def global_options(
    ctx: typer.Context,
    store: Optional[str] = typer.Option(
        None, "--store", envvar="BMSDB_STORE",
        help="Archive folder (default: $BMSDB_STORE, else ./bmsdb-archive)."),
):
    ctx.obj = {"store": store}


def store_of(ctx: typer.Context) -> str:
    """The archive folder chosen by --store, $BMSDB_STORE, or the default."""
    root = ctx.find_root()
    store = (root.obj or {}).get("store") if root.obj else None
    return store or os.environ.get("BMSDB_STORE") or "bmsdb-archive"


def command_tree() -> LazyGroup:
    """The click group of ``bmsdb`` with every command loaded."""
    return typer.main.get_command(app).load_all()


def _library_error(exc: BaseException):
    """``exc`` if it is a BmsdbError. bmsdb.errors is looked up, not imported:
    a BmsdbError can only have been raised by a command that imported it."""
    errors = sys.modules.get("bmsdb.errors")
    return exc if errors is not None and isinstance(exc, errors.BmsdbError) else None


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; every BmsdbError becomes one line on stderr and its exit code."""
    try:
        # without standalone mode, click returns a command's typer.Exit code
        code = app(args=argv, prog_name="bmsdb", standalone_mode=False)
    except typer.Exit as exc:
        return exc.exit_code
    except typer.Abort:
        print("bmsdb: aborted", file=sys.stderr)
        return 130
    except USAGE_ERRORS as exc:
        exc.show()
        return exc.exit_code
    except KeyboardInterrupt:
        print("bmsdb: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:
        error = _library_error(exc)
        if error is None:
            raise
        print(f"bmsdb: error: {error}", file=sys.stderr)
        return error.exit_code
    return code if isinstance(code, int) else 0
