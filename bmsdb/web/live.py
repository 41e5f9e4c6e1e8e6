"""The live page: the rolling triangle spectrum, the stick figure and the event
log of a :class:`~bmsdb.live.LiveSession`, pushed to browsers over a WebSocket.

:class:`LiveHub` is the session's ``on_event``/``on_frame`` and fans each
message out to every connected page (a slow page loses rows, never events);
it keeps the last rows and events so a page opened mid-take starts full.
:func:`live_routes` gives the routes (``/live``, ``/live/ws``,
``/live/api/state``) to add to any Starlette app; :func:`create_live_app` is
the stand-alone app of ``bmsdb live --serve``.

Messages (JSON): ``{"type": "take", ...}`` (bones, parents, rates),
``{"type": "row", "frame", "t", "z", "zs", "pose"}`` (the newest ``span``
values of the frame's rows of Z and Z* in tenths of a degree, newest first,
and joint positions in cm, x and y), ``{"type": "event", "event": {...}}``.
"""
from __future__ import annotations

import asyncio
import threading
from collections import deque

import numpy as np
from starlette.applications import Starlette
from starlette.responses import FileResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from .app import STATIC

#: frames of lag the page's triangle shows (10 s at 30 Hz)
DEFAULT_SPAN = 300
#: messages a page may fall behind by before its rows are skipped
CLIENT_BACKLOG = 256


class LiveHub:
    """Thread-safe fan-out from the analysis thread to the pages' event loops."""

    def __init__(self, span: int = DEFAULT_SPAN, keep_events: int = 500):
        self.span = int(span)
        self._lock = threading.Lock()
        self._clients: dict[asyncio.Queue, asyncio.AbstractEventLoop] = {}
        self._take: dict | None = None
        self._rows: deque = deque(maxlen=self.span)
        self._events: deque = deque(maxlen=keep_events)
        self.frames = 0

    # ---- from the session ---------------------------------------------------------
    def on_event(self, event: dict) -> None:
        message = {"type": "event", "event": event}
        with self._lock:
            self._events.append(message)
        self._broadcast(message, droppable=False)

    def on_frame(self, info: dict) -> None:
        if info["kind"] == "take":
            message = {"type": "take", **{k: v for k, v in info.items() if k != "kind"}}
            with self._lock:
                self._take = message
                self._rows.clear()
            self._broadcast(message, droppable=False)
            return
        message = {"type": "row", "frame": info["frame"], "t": info["t"],
                   "z": _tenths(info["z_deg"], self.span), "zs": _tenths(info["zs_deg"], self.span),
                   "pose": np.round(info["positions"][:, :2] * 100.0, 1).tolist()}
        with self._lock:
            self._rows.append(message)
            self.frames += 1
        self._broadcast(message, droppable=True)

    # ---- to the pages ---------------------------------------------------------------
    def subscribe(self, loop: asyncio.AbstractEventLoop) -> tuple[asyncio.Queue, list]:
        """A queue for one page and what it should draw first."""
        queue: asyncio.Queue = asyncio.Queue()
        with self._lock:
            self._clients[queue] = loop
            first = ([self._take] if self._take else []) + list(self._rows) + list(self._events)
        return queue, first

    def unsubscribe(self, queue: asyncio.Queue) -> None:
        with self._lock:
            self._clients.pop(queue, None)

    def state(self) -> dict:
        with self._lock:
            return {"take": self._take, "frames": self.frames, "rows": len(self._rows),
                    "events": [m["event"] for m in self._events],
                    "clients": len(self._clients)}

    def _broadcast(self, message: dict, droppable: bool) -> None:
        with self._lock:
            clients = list(self._clients.items())
        for queue, loop in clients:
            if droppable and queue.qsize() > CLIENT_BACKLOG:
                continue
            try:
                loop.call_soon_threadsafe(queue.put_nowait, message)
            except RuntimeError:          # that page's loop has closed
                self.unsubscribe(queue)


def _tenths(row: np.ndarray, span: int) -> list[int]:
    """The newest ``span`` values of a row, newest first, in tenths of a degree."""
    tail = np.asarray(row)[::-1][:span]
    return np.rint(tail * 10.0).astype(int).tolist()


def live_routes(hub: LiveHub) -> list:
    """The live page's routes over a hub."""

    def page(request):
        return FileResponse(STATIC / "live.html", headers={"Cache-Control": "no-cache"})

    def state(request):
        return JSONResponse(hub.state())

    async def socket(websocket: WebSocket):
        await websocket.accept()
        queue, first = hub.subscribe(asyncio.get_running_loop())
        try:
            for message in first:
                await websocket.send_json(message)
            while True:
                await websocket.send_json(await queue.get())
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            hub.unsubscribe(queue)

    return [Route("/live", page), Route("/live/api/state", state),
            WebSocketRoute("/live/ws", socket)]


def create_live_app(hub: LiveHub, *, on_startup=None, allowed_hosts=None) -> Starlette:
    """The stand-alone live app: the page at / (-> /live) and its assets.
    ``on_startup()`` runs once the server is up (e.g. to start the source)."""
    from contextlib import asynccontextmanager

    from starlette.middleware import Middleware
    from starlette.middleware.trustedhost import TrustedHostMiddleware

    @asynccontextmanager
    async def lifespan(app):
        if on_startup is not None:
            on_startup()
        yield

    def home(request):
        return RedirectResponse("/live")

    def no_favicon(request):
        return Response(status_code=204)

    routes = [Route("/", home), Route("/favicon.ico", no_favicon), *live_routes(hub),
              Mount("/static", StaticFiles(directory=STATIC), name="static")]
    middleware = [Middleware(TrustedHostMiddleware, allowed_hosts=allowed_hosts)] if allowed_hosts else []
    return Starlette(routes=routes, middleware=middleware, lifespan=lifespan)


__all__ = ["LiveHub", "live_routes", "create_live_app", "DEFAULT_SPAN"]
