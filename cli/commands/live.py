"""``bmsdb live``: the spectrum and motifs of a performance as it happens, as
JSON lines on stdout (and, with --serve, on a live page)."""
from __future__ import annotations

import math
import sys
import threading
from typing import Optional

import typer

HELP = (
    "Analyse a stream of frames live: each frame adds a row of the bilateral spectrum over "
    "a rolling window, and motifs (anti-phase, path and reflected repetitions, symmetric "
    "motion, stillness) are printed as JSON lines the moment the evidence is there: "
    '{"t", "event": begin|update|end|match|error|dropped|take, "motif", "interval", '
    '"partner", "period", "score"}, seconds of stream time.\n\n'
    "One source: --listen tcp://HOST:PORT (BVH as broadcasters send it: a HIERARCHY header, "
    "then a frame line at a time; a new header or a new connection is a new take), "
    "--replay FILE (BVH or AMC, at its frame rate times --speed), or --stdin (BVH text).\n\n"
    "--archive STORE matches the last 2 s against the archive's pose index and reports the "
    "best plain and mirrored matches within the angle bound. --serve shows the rolling "
    "spectrum, a stick figure and the event log at http://HOST:PORT/live.")


def register(app: typer.Typer) -> None:
    @app.command(help=HELP)
    def live(listen: Optional[str] = typer.Option(None, "--listen", help="Accept BVH streams at tcp://HOST:PORT."),
             replay: Optional[str] = typer.Option(None, "--replay", help="Play a BVH or AMC file."),
             stdin: bool = typer.Option(False, "--stdin", help="Read BVH text from standard input."),
             asf: Optional[str] = typer.Option(None, "--asf", help="ASF skeleton of an AMC replay (default: beside it)."),
             fps: Optional[float] = typer.Option(None, "--fps", help="Frame rate (a replay's: default metadata or the file's; a stream's when it sends no Frame Time)."),
             speed: float = typer.Option(1.0, "--speed", help="Replay this many times faster than real time (0: as fast as it can, nothing dropped)."),
             window: float = typer.Option(60.0, "--window", help="Rolling window, seconds."),
             archive: Optional[str] = typer.Option(None, "--archive", help="Match the last 2 s against this archive's pose index."),
             serve: bool = typer.Option(False, "--serve", help="Also show the live page at http://HOST:PORT/live."),
             host: str = typer.Option("127.0.0.1", "--host", help="Address of the live page (default: loopback only)."),
             port: int = typer.Option(8766, "--port", help="TCP port of the live page."),
             allow_remote: bool = typer.Option(False, "--allow-remote", help="Let --listen bind an address other than loopback.")):
        from bmsdb.errors import ParameterError
        from bmsdb.live import LiveOptions, LiveSession, listen_tcp, parse_listen_address, run_items, text_items

        sources = [s for s in (listen, replay, stdin or None) if s]
        if len(sources) != 1:
            raise ParameterError("give one source: --listen tcp://HOST:PORT, --replay FILE or --stdin")
        if listen and not allow_remote:
            bind, _ = parse_listen_address(listen)
            if not (bind in ("localhost", "::1") or bind.startswith("127.")):
                raise ParameterError(f"--listen {listen}: not a loopback address; give "
                                     "--allow-remote to accept streams from other machines")
        if not (math.isfinite(speed) and speed >= 0):
            raise ParameterError(f"--speed must be 0 or more, got {speed}")
        options = LiveOptions(window_s=window)
        lock = threading.Lock()
        hub = None

        def print_event(event: dict) -> None:
            import json
            with lock:
                sys.stdout.write(json.dumps(event) + "\n")
                sys.stdout.flush()
            if hub is not None:
                hub.on_event(event)

        opened = None
        if archive:
            from bmsdb.archive import Archive
            opened = Archive.open(archive)

        def session() -> LiveSession:
            return LiveSession(print_event, options=options, archive=opened,
                               on_frame=hub.on_frame if hub is not None else None)

        stop = threading.Event()

        def run_source() -> None:
            if replay:
                from bmsdb.clip import read_clip_with_sheet
                from bmsdb.live import clip_items
                clip = read_clip_with_sheet(replay, asf=asf, fps=fps)
                # speed 0: as fast as the analysis goes, nothing dropped
                run_items(clip_items(clip, speed or math.inf), session(),
                          max_backlog_s=math.inf if speed == 0 else 1.0, stop=stop)
            elif stdin:
                run_items(text_items(sys.stdin, "<stdin>", fps), session(), stop=stop)
            else:
                listen_tcp(listen, session, fps=fps, stop=stop,
                           on_listening=lambda a: typer.echo(f"bmsdb: listening on tcp://{a[0]}:{a[1]}", err=True))

        try:
            if not serve:
                run_source()
                return
            from bmsdb.web import allowed_hosts_for
            from bmsdb.web.live import LiveHub, create_live_app
            import uvicorn
            hub = LiveHub()
            worker = threading.Thread(target=run_source, name="bmsdb-live-source", daemon=True)
            app = create_live_app(hub, on_startup=worker.start, allowed_hosts=allowed_hosts_for(host))
            typer.echo(f"bmsdb: live page at http://{host}:{port}/live (Ctrl-C stops)", err=True)
            uvicorn.run(app, host=host, port=port, log_level="warning")
        finally:
            stop.set()
            if opened is not None:
                opened.close()
