"""The archive in a browser: a small read-only web server (``bmsdb serve``).

:func:`open_app` makes the application over an archive folder; :func:`serve`
runs it with uvicorn. The page, its scripts and styles are files of this
package (``static/``): nothing comes from the internet. The JSON API under the
page is described in the README (section "The browser").
"""
from __future__ import annotations

from .service import DEFAULT_CACHE_BYTES, BrowserService

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
_LOOPBACK = ("127.0.0.1", "localhost")


def allowed_hosts_for(host: str) -> list[str] | None:
    """Host headers to answer: on loopback only loopback names (so a web page
    elsewhere cannot reach the archive by DNS rebinding); otherwise any (the
    middleware cannot parse IPv6 literals such as [::1], so those answer any)."""
    return list(_LOOPBACK) if host in _LOOPBACK or host.startswith("127.") else None


def open_app(store, *, warm: bool = False, cache_bytes: int = DEFAULT_CACHE_BYTES,
             allowed_hosts: list[str] | None = None):
    """The web application over the archive at ``store`` (opened read-only in
    use: no request writes). The archive closes when the app shuts down."""
    from ..archive import Archive
    from .app import create_app

    archive = Archive.open(store)
    try:
        service = BrowserService(archive, cache_bytes=cache_bytes)
        return create_app(service, warm=warm, allowed_hosts=allowed_hosts)
    except BaseException:
        archive.close()
        raise


def run_app(app, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
            log_level: str = "info") -> None:
    """Serve an app from :func:`open_app` with uvicorn until interrupted (its
    access log goes to stderr)."""
    import uvicorn

    uvicorn.run(app, host=host, port=port, log_level=log_level, access_log=True)


def serve(store, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, warm: bool = False,
          cache_bytes: int = DEFAULT_CACHE_BYTES, log_level: str = "info") -> None:
    """Open the archive and serve it until interrupted."""
    app = open_app(store, warm=warm, cache_bytes=cache_bytes,
                   allowed_hosts=allowed_hosts_for(host))
    run_app(app, host=host, port=port, log_level=log_level)


__all__ = ["open_app", "run_app", "serve", "BrowserService", "allowed_hosts_for",
           "DEFAULT_HOST", "DEFAULT_PORT", "DEFAULT_CACHE_BYTES"]
