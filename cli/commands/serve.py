"""``bmsdb serve``: the archive in a browser (a small read-only web server)."""
from __future__ import annotations

import typer

from ..main import store_of


def register(app: typer.Typer) -> None:
    @app.command()
    def serve(ctx: typer.Context,
              host: str = typer.Option("127.0.0.1", "--host",
                                       help="Address to listen on (default: loopback only)."),
              port: int = typer.Option(8765, "--port", help="TCP port."),
              warm: bool = typer.Option(False, "--warm/--no-warm",
                                        help="Precompute every clip's pictures and motif "
                                             "analyses in the background from start-up (reads "
                                             "every clip; by default each is made when first "
                                             "asked for)."),
              cache_mb: int = typer.Option(128, "--cache-mb", min=16,
                                           help="Memory for cached pictures and poses (MB).")):
        """Browse the archive at http://HOST:PORT/: clips, spectra, motifs, a stick-figure
        player and phrase queries, with a JSON API under /api/ (see the README). Read-only;
        every page asset is served from the package, so it works with no internet."""
        from bmsdb.web import allowed_hosts_for, open_app, run_app

        app = open_app(store_of(ctx), warm=warm, cache_bytes=cache_mb << 20,
                       allowed_hosts=allowed_hosts_for(host))
        typer.echo(f"bmsdb: serving {store_of(ctx)} at http://{host}:{port}/ (Ctrl-C stops)",
                   err=True)
        run_app(app, host=host, port=port)
