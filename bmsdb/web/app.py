"""The web application: routes of the JSON API and the pages, over a
:class:`~bmsdb.web.service.BrowserService`. Read-only (GET only); every answer
to a bad request is a 4xx JSON ``{"error", "message"}``, never a traceback.

Built on Starlette (an ASGI toolkit): small, typed, well kept, and its test
client runs the app in-process. Endpoints are plain functions, which Starlette
runs in its thread pool, so a slow picture never blocks a hover.
"""
from __future__ import annotations

import logging
import math
import threading
from contextlib import asynccontextmanager
from pathlib import Path

from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import JSONResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from ..errors import BmsdbError, NotFoundError, ParameterError, ParseError, SkeletonError, StoreError
from ..query import parse_tempo
from .service import DEFAULT_PAGE, MAX_JSON_POSES, BrowserService, ServerBusy

log = logging.getLogger("bmsdb.web")
STATIC = Path(__file__).resolve().parent / "static"
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off", ""}


# ---- parameters ---------------------------------------------------------------------
def _int(request: Request, name: str, default: int | None = None, *, required: bool = False) -> int | None:
    text = request.query_params.get(name)
    if text is None or text == "":
        if required:
            raise ParameterError(f"parameter {name!r} is required (a whole number)")
        return default
    try:
        return int(text)
    except ValueError:
        raise ParameterError(f"parameter {name!r} must be a whole number, got {text!r}") from None


def _float(request: Request, name: str) -> float | None:
    text = request.query_params.get(name)
    if text is None or text == "":
        return None
    try:
        value = float(text)
    except ValueError:
        raise ParameterError(f"parameter {name!r} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise ParameterError(f"parameter {name!r} must be a finite number, got {text!r}")
    return value


def _bool(request: Request, name: str) -> bool:
    text = (request.query_params.get(name) or "").strip().lower()
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    raise ParameterError(f"parameter {name!r} must be true or false, got {text!r}")


def _text(request: Request, name: str, *, required: bool = False) -> str | None:
    text = request.query_params.get(name)
    if required and not text:
        raise ParameterError(f"parameter {name!r} is required")
    return text or None


def _where(request: Request) -> list[tuple[str, str]]:
    pairs = []
    for item in request.query_params.getlist("where"):
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ParameterError(f"where={item!r}: give KEY=VALUE")
        pairs.append((key.strip(), value.strip()))
    return pairs


def _tempo(request: Request) -> tuple[float, float]:
    text = request.query_params.get("tempo") or "0.8-1.25"
    low, high = parse_tempo(text)
    if not (math.isfinite(low) and math.isfinite(high) and 0.25 <= low <= high <= 4.0):
        raise ParameterError(f"tempo {text!r}: give LOW-HIGH with 0.25 <= LOW <= HIGH <= 4")
    return low, high


def _name(request: Request) -> str:
    return request.path_params["name"]


# ---- answers --------------------------------------------------------------------------
def _png(rendered) -> Response:
    return Response(rendered.png, media_type="image/png",
                    headers={"Cache-Control": "no-cache"})


def _status_of(exc: BmsdbError) -> int:
    if isinstance(exc, NotFoundError):
        return 404
    if isinstance(exc, (ParameterError, ParseError, SkeletonError)):
        return 400
    if isinstance(exc, (StoreError, ServerBusy)):  # no index yet, a damaged file, too busy: not now
        return 503
    return 400


def _error(status: int, error: str, message: str) -> JSONResponse:
    return JSONResponse({"error": error, "message": message}, status_code=status)


async def _on_bmsdb_error(request: Request, exc: BmsdbError) -> JSONResponse:
    response = _error(_status_of(exc), type(exc).__name__, str(exc))
    if isinstance(exc, ServerBusy):
        response.headers["Retry-After"] = str(exc.retry_after)
    return response


async def _on_http_error(request: Request, exc: HTTPException) -> JSONResponse:
    names = {404: "NotFound", 405: "MethodNotAllowed"}
    message = exc.detail if exc.status_code != 404 else f"nothing at {request.url.path}"
    return _error(exc.status_code, names.get(exc.status_code, "HTTPError"), str(message))


async def _on_crash(request: Request, exc: Exception) -> JSONResponse:
    log.exception("%s %s failed", request.method, request.url.path)
    return _error(500, "InternalError", "the server failed on this request; see its log")


# ---- the app ----------------------------------------------------------------------------
def create_app(service: BrowserService, *, warm: bool = False,
               allowed_hosts: list[str] | None = None, close_archive: bool = True,
               live=None) -> Starlette:
    """The Starlette app over a service. ``warm``: fill the caches in a background
    thread from start-up (reads every clip; off by default, everything is made
    when first asked for); ``allowed_hosts``: Host headers to answer (a guard
    against DNS rebinding when bound to loopback; None answers any); ``live``: a
    :class:`~bmsdb.web.live.LiveHub` whose page is then served at /live."""

    def page(file: str):
        # Read once and answered on the event loop: a page is a few kB, and a
        # FileResponse costs trips to the thread pool, which under load made pages
        # the slowest answers.
        body = (STATIC / file).read_bytes()

        async def endpoint(request: Request) -> Response:
            return Response(body, media_type="text/html; charset=utf-8",
                            headers={"Cache-Control": "no-cache"})
        return endpoint

    def clips(request: Request):
        return JSONResponse(service.list_clips(
            motif=_text(request, "motif"), q=_text(request, "q"), where=_where(request),
            limit=_int(request, "limit", DEFAULT_PAGE), offset=_int(request, "offset", 0),
            after=_text(request, "after")))

    def clip(request: Request):
        return JSONResponse(service.describe(_name(request)))

    def spectrum_info(request: Request):
        return JSONResponse(_spectrum(request).metadata)

    def spectrum_png(request: Request):
        return _png(_spectrum(request))

    def _spectrum(request: Request):
        return service.spectrum(_name(request), request.query_params.get("view", "triangle"),
                                _float(request, "theta_max"))

    def poses(request: Request):
        view, positions, frames = service.poses(_name(request), _int(request, "start"),
                                                _int(request, "end"), _int(request, "step", 1),
                                                _int(request, "max"))
        kind = request.query_params.get("format", "json")
        if kind == "f32":  # what the page takes: little-endian float32, (frames, bones, 3)
            return Response(positions.astype("<f4").tobytes(), media_type="application/octet-stream",
                            headers={"X-Bmsdb-Frames": str(len(frames)),
                                     "X-Bmsdb-Bones": str(len(view.bones)),
                                     "X-Bmsdb-Start": str(frames.start),
                                     "X-Bmsdb-Step": str(frames.step),
                                     "Cache-Control": "no-cache"})
        if kind != "json":
            raise ParameterError(f"format must be json or f32, got {kind!r}")
        if len(frames) > MAX_JSON_POSES:
            raise ParameterError(f"{len(frames)} poses is too many for JSON (at most "
                                 f"{MAX_JSON_POSES}); give a step, a shorter range, or format=f32")
        return JSONResponse({"clip": view.name, "fps": view.fps, "start": frames.start,
                             "end": frames.stop, "step": frames.step, "frames": list(frames),
                             "bones": list(view.bones), "parents": view.parents.tolist(),
                             "bone_twins": view.bone_twins.tolist(),
                             "units": "m", "axes": "Y up, +Z forward, +X the subject's left",
                             "positions": positions.round(4).tolist()})

    def distance(request: Request):
        return JSONResponse(service.distance(_name(request), _int(request, "i", required=True),
                                             _int(request, "j", required=True),
                                             vs=_text(request, "vs")))

    def motifs(request: Request):
        return JSONResponse(service.motifs(_name(request)))

    def phrase(request: Request):
        tempo = _tempo(request)
        return JSONResponse(service.phrase(
            _text(request, "clip", required=True), _int(request, "start", required=True),
            _int(request, "end", required=True), reflected=_bool(request, "reflected"),
            reversed=_bool(request, "reversed"), tempo=tempo, top=_int(request, "top", 10)))

    def _cross(request: Request):
        return service.cross(_text(request, "a", required=True), _text(request, "b", required=True),
                             _float(request, "theta_max"))

    def cross_info(request: Request):
        return JSONResponse(_cross(request).metadata)

    def cross_png(request: Request):
        return _png(_cross(request))

    def status(request: Request):
        return JSONResponse(service.status())

    def motif_table(request: Request):
        return JSONResponse(service.motif_table())

    def relation_table(request: Request):
        return JSONResponse(service.relation_table())

    def families(request: Request):
        return JSONResponse(service.families(
            min_members=_int(request, "min_members", 2), relation=_text(request, "relation"),
            clip=_text(request, "clip")))

    def family(request: Request):
        text = request.path_params["id"]
        try:
            family_id = int(text)
        except ValueError:
            raise ParameterError(f"a family id is a whole number, got {text!r}") from None
        return JSONResponse(service.family(family_id))

    def clip_families(request: Request):
        name = _name(request)
        return JSONResponse({"clip": name, "families": service.clip_families(name)})

    def no_favicon(request: Request):
        return Response(status_code=204)

    routes = [
        Route("/", page("index.html")),
        Route("/clip/{name}", page("clip.html")),
        Route("/families", page("families.html")),
        Route("/favicon.ico", no_favicon),
        Route("/api/status", status),
        Route("/api/motifs", motif_table),
        Route("/api/clips", clips),
        Route("/api/clips/{name}", clip),
        Route("/api/clips/{name}/spectrum", spectrum_info),
        Route("/api/clips/{name}/spectrum.png", spectrum_png),
        Route("/api/clips/{name}/poses", poses),
        Route("/api/clips/{name}/distance", distance),
        Route("/api/clips/{name}/motifs", motifs),
        Route("/api/clips/{name}/families", clip_families),
        Route("/api/relations", relation_table),
        Route("/api/families", families),
        Route("/api/families/{id}", family),
        Route("/api/query/phrase", phrase),
        Route("/api/cross", cross_info),
        Route("/api/cross.png", cross_png),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]
    if live is not None:
        from .live import live_routes
        routes[-1:-1] = live_routes(live)

    @asynccontextmanager
    async def lifespan(app):
        stop = threading.Event()

        def background():
            service.prepare()
            if warm:
                service.warm(stop)

        worker = threading.Thread(target=background, name="bmsdb-prepare", daemon=True)
        worker.start()
        try:
            yield
        finally:
            stop.set()
            worker.join(timeout=30)
            service.close()
            if close_archive:
                service.archive.close()

    middleware = [Middleware(TrustedHostMiddleware, allowed_hosts=allowed_hosts)] if allowed_hosts else []
    return Starlette(routes=routes, middleware=middleware, lifespan=lifespan,
                     exception_handlers={BmsdbError: _on_bmsdb_error,
                                         HTTPException: _on_http_error,
                                         Exception: _on_crash})
