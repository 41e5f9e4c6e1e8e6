"""The ``bmsdb`` command: global options, command registration, and the one
place where library errors become messages and exit codes."""
from __future__ import annotations

import importlib
import os
import sys
from typing import Optional

import typer

from bmsdb.errors import BmsdbError

try:  # typer >= 0.22 carries its own click; older ones use the click package
    from typer._click.exceptions import ClickException as _TyperClickException
except ImportError:  # pragma: no cover - depends on the typer release
    _TyperClickException = None
try:
    from click.exceptions import ClickException as _ClickException
except ImportError:  # pragma: no cover
    _ClickException = None
USAGE_ERRORS = tuple(e for e in (_TyperClickException, _ClickException) if e is not None)

app = typer.Typer(
    name="bmsdb",
    help="A motion-capture database indexed by the bilateral motion spectrum.\n\n"
         "CLIP arguments are AMC files (the ASF is found beside them by CMU naming) "
         "or, with an archive, clip names.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

#: Each module in cli/commands/ defines ``register(app)``; add new ones here.
COMMAND_MODULES = ("clipinfo", "motifs", "archive", "spectrum", "retrieval", "splice", "serve")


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


for _module in COMMAND_MODULES:
    importlib.import_module(f"bmsdb_cli.commands.{_module}").register(app)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; every BmsdbError becomes one line on stderr and its exit code."""
    try:
        # without standalone mode, click returns a command's typer.Exit code
        code = app(args=argv, prog_name="bmsdb", standalone_mode=False)
    except BmsdbError as exc:
        print(f"bmsdb: error: {exc}", file=sys.stderr)
        return exc.exit_code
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
    return code if isinstance(code, int) else 0

