"""``bmsdb serve`` under load, on loopback: many clients at once on the clip
pages' endpoints (records, spectra, poses, hovers, motifs, phrase queries,
cross-spectra), every answer checked; then hostile requests (frames out of
range, huge ranges, odd clip names, SQL in search boxes and ``--where``),
each a 4xx JSON error or plain data, and the server unharmed afterwards.

``load()`` and ``serve()`` are used by ``bench/reliability.py`` (30 s there, a
few seconds here).
"""
from __future__ import annotations

import http.client
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
import urllib.parse
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from bmsdb.archive import Archive
from bmsdb.errors import BmsdbError
from bmsdb.web.testing import free_port
from conftest import FIXTURES, ROOT
from test_archive_support import pg_url  # noqa: F401  (the fixture)

SHEET = FIXTURES / "cmu-mocap-index.tsv"
CLIPS = {"07_01": 316, "09_06": 141, "05_11": None}   # name: frames (filled in below)
LOAD_SECONDS = float(os.environ.get("BMSDB_LOAD_SECONDS", "5"))
CLIENTS = int(os.environ.get("BMSDB_LOAD_CLIENTS", "16"))
PNG = b"\x89PNG\r\n\x1a\n"


# ---- the server ----------------------------------------------------------------------
def make_archive(store: Path) -> dict[str, int]:
    """The three fixture clips (walk, run, dance) with metadata and index:
    {name: frames}."""
    with Archive.init(store) as archive:
        report = archive.ingest([FIXTURES / f"{n}.amc" for n in CLIPS], meta=SHEET)
        assert report.ok, report.to_dict()
        return {row["name"]: row["frames"] for row in archive.list_clips()}


@contextmanager
def serve(store: Path, warm_timeout: float = 120.0):
    """``bmsdb serve`` as a subprocess on a free loopback port (a process group
    of its own); yields (host, port, log) once it has loaded its kernels and pose
    index (it reads no clip at start: the load meets a server making pictures and
    analyses on demand)."""
    port = free_port()
    process = subprocess.Popen(
        [sys.executable, "-c", "import sys; from bmsdb_cli.main import main; sys.exit(main())",
         "--store", os.fspath(store), "serve", "--host", "127.0.0.1", "--port", str(port)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True)
    log: list[str] = []
    reader = threading.Thread(target=lambda: log.extend(process.stderr), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + warm_timeout
        while True:
            assert process.poll() is None, "".join(log)
            assert time.monotonic() < deadline, "the server did not start"
            try:
                status, _, body = request("127.0.0.1", port, "/api/status")
                if status == 200 and json.loads(body)["warm"]["prepared"]:
                    break
            except OSError:
                pass
            time.sleep(0.2)
        yield "127.0.0.1", port, log
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGTERM)
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
        reader.join(timeout=5)


def request(host: str, port: int, path: str, method: str = "GET", headers=None,
            connection: http.client.HTTPConnection | None = None):
    """(status, headers, body) of one request; the path is sent as given."""
    conn = connection or http.client.HTTPConnection(host, port, timeout=60)
    try:
        conn.request(method, path, headers=headers or {})
        response = conn.getresponse()
        return response.status, dict(response.getheaders()), response.read()
    finally:
        if connection is None:
            conn.close()


# ---- the load --------------------------------------------------------------------------
def _requests(rng: random.Random, clips: dict[str, int]):
    """One request of the page's mix: (kind, path, check(headers, body))."""
    name = rng.choice(sorted(clips))
    other = rng.choice(sorted(clips))
    n = clips[name]
    q = urllib.parse.quote
    kind = rng.choices(["hover", "poses", "spectrum", "record", "list", "motifs", "phrase",
                        "cross", "page"], weights=[30, 12, 12, 8, 8, 6, 6, 3, 3])[0]
    if kind == "hover":
        i, j = rng.randrange(n), rng.randrange(clips[other])
        return kind, f"/api/clips/{name}/distance?i={i}&j={j}&vs={other}", _json_with("z_star")
    if kind == "poses":
        a = rng.randrange(n - 1)
        b = rng.randrange(a + 1, n + 1)
        bones = 31
        return kind, f"/api/clips/{name}/poses?start={a}&end={b}&format=f32", \
            lambda h, body, k=b - a: len(body) == k * bones * 3 * 4
    if kind == "spectrum":
        view = rng.choice(["triangle", "square"])
        theta = rng.choice(["", "&theta_max=20", "&theta_max=45"])
        if rng.random() < 0.5:
            return kind, f"/api/clips/{name}/spectrum.png?view={view}{theta}", \
                lambda h, body: body[:8] == PNG
        return kind, f"/api/clips/{name}/spectrum?view={view}{theta}", _json_with("box")
    if kind == "record":
        return kind, f"/api/clips/{name}", _json_with("skeleton_bones")
    if kind == "list":
        query = rng.choice(["", "?q=walk", "?motif=anti_phase", f"?where={q('subject=7')}"])
        return kind, f"/api/clips{query}", _json_with("clips")
    if kind == "motifs":
        return kind, f"/api/clips/{name}/motifs", _json_with("segments")
    if kind == "phrase":
        a = rng.randrange(n - 40)
        flags = rng.choice(["", "&reflected=true", "&reversed=true"])
        return kind, f"/api/query/phrase?clip={name}&start={a}&end={a + 40}{flags}", \
            _json_with("hits")
    if kind == "cross":
        return kind, f"/api/cross.png?a={name}&b={other}", lambda h, body: body[:8] == PNG
    return kind, rng.choice(["/", f"/clip/{name}"]), lambda h, body: b"<html" in body.lower()


def _json_with(key: str):
    return lambda headers, body: key in json.loads(body)


@dataclass
class LoadResult:
    seconds: float
    clients: int
    latencies: dict[str, list[float]] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)

    @property
    def requests(self) -> int:
        return sum(len(v) for v in self.latencies.values())

    def percentile(self, p: float, kind: str | None = None) -> float:
        values = sorted(self.latencies.get(kind, []) if kind else
                        [x for v in self.latencies.values() for x in v])
        if not values:
            return float("nan")
        return values[min(len(values) - 1, int(round(p / 100 * (len(values) - 1))))]

    def summary(self) -> dict:
        return {"clients": self.clients, "seconds": round(self.seconds, 1),
                "requests": self.requests, "errors": len(self.errors),
                "per_second": round(self.requests / self.seconds, 1),
                "p50_ms": round(1000 * self.percentile(50), 1),
                "p99_ms": round(1000 * self.percentile(99), 1),
                "by_kind": {k: {"n": len(v), "p50_ms": round(1000 * self.percentile(50, k), 1),
                                "p99_ms": round(1000 * self.percentile(99, k), 1)}
                            for k, v in sorted(self.latencies.items())}}


def load(host: str, port: int, clips: dict[str, int], seconds: float = LOAD_SECONDS,
         clients: int = CLIENTS, seed: int = 0) -> LoadResult:
    """``clients`` threads, each with a keep-alive connection, sending the page's
    request mix for ``seconds``; every answer must be a 200 of the right kind."""
    result = LoadResult(seconds, clients)
    lock = threading.Lock()
    stop = time.monotonic() + seconds

    def client(k: int) -> None:
        rng = random.Random(seed * 1000 + k)
        conn = http.client.HTTPConnection(host, port, timeout=60)
        mine: dict[str, list[float]] = {}
        errors = []
        while time.monotonic() < stop:
            kind, path, check = _requests(rng, clips)
            started = time.perf_counter()
            try:
                status, headers, body = request(host, port, path, connection=conn)
                ok = status == 200 and check(headers, body)
            except (OSError, http.client.HTTPException, ValueError) as exc:
                status, body, ok = type(exc).__name__, b"", False
                conn.close()
                conn = http.client.HTTPConnection(host, port, timeout=60)
            mine.setdefault(kind, []).append(time.perf_counter() - started)
            if not ok:
                errors.append(f"{path}: {status} {body[:200]!r}")
        conn.close()
        with lock:
            for kind, values in mine.items():
                result.latencies.setdefault(kind, []).extend(values)
            result.errors.extend(errors)

    threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
    begun = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    result.seconds = time.monotonic() - begun
    return result


# ---- the tests ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def server(tmp_path_factory):
    store = tmp_path_factory.mktemp("load") / "archive"
    clips = make_archive(store)
    with serve(store) as (host, port, log):
        yield host, port, clips, store, log


def test_many_clients_at_once_get_only_right_answers(server):
    host, port, clips, _, log = server
    result = load(host, port, clips)
    summary = result.summary()
    print(f"load: {json.dumps(summary)}")
    assert result.errors == [], result.errors[:10]
    assert set(result.latencies) >= {"hover", "poses", "spectrum", "phrase", "list"}
    assert result.requests >= 20 * LOAD_SECONDS, summary
    # a hover (one row of the spectra) is never stuck behind the heavy requests for long
    assert result.percentile(50, "hover") < 1.0, summary
    assert "Traceback" not in "".join(log)


HOSTILE = [
    # frames out of range, huge and empty ranges, nonsense numbers
    ("/api/clips/07_01/poses?start=0&end=100000000000", 400),
    ("/api/clips/07_01/poses?start=-5&end=10", 400),
    ("/api/clips/07_01/poses?start=10&end=10", 400),
    ("/api/clips/07_01/poses?step=0", 400),
    ("/api/clips/07_01/poses?max=-1", 400),
    ("/api/clips/07_01/poses?start=1e3", 400),
    ("/api/clips/07_01/poses?start=0&end=316&format=../../etc/passwd", 400),
    ("/api/clips/07_01/distance?i=316&j=0", 400),
    ("/api/clips/07_01/distance?i=0&j=99999999999999999999999999", 400),
    ("/api/clips/07_01/distance?i=-1&j=0", 400),
    ("/api/clips/07_01/distance?i=0", 400),
    ("/api/clips/07_01/spectrum.png?theta_max=nan", 400),
    ("/api/clips/07_01/spectrum.png?theta_max=-30", 400),
    ("/api/clips/07_01/spectrum.png?theta_max=1e308", 400),
    ("/api/clips/07_01/spectrum.png?view=%27%3B--", 400),
    ("/api/query/phrase?clip=07_01&start=0&end=100000000000", 400),
    ("/api/query/phrase?clip=07_01&start=200&end=100", 400),
    ("/api/query/phrase?clip=07_01&start=0&end=100&top=1000000000", 400),
    ("/api/query/phrase?clip=07_01&start=0&end=100&tempo=0-1000", 400),
    ("/api/cross.png?a=07_01&b=07_01&theta_max=inf", 400),
    # odd clip names: looked up in the catalogue, never used as paths
    ("/api/clips/..%2F..%2F..%2Fetc%2Fpasswd", 404),
    ("/api/clips/..%2Farchive.json/poses", 404),
    ("/api/clips/07_01%2F..%2F..%2Farchive.json", 404),
    ("/api/clips/07%2001", 404),
    ("/api/clips/%20", 404),
    ("/api/clips/%E2%98%83%E2%80%AE10_70", 404),
    ("/api/clips/07_01%00.h5", 404),
    ("/api/clips/%27%20OR%20%271%27%3D%271", 404),
    ("/api/clips/" + "x" * 4000, 404),
    ("/api/query/phrase?clip=%2Fetc%2Fpasswd&start=0&end=50", 404),
    ("/api/query/phrase?clip=07_01%27--&start=0&end=50", 404),
    ("/api/cross.png?a=07_01&b=..%2F09_06", 404),
    ("/static/..%2F..%2F..%2Farchive.json", 404),
    ("/api/clips?motif=%27%3B%20DROP%20TABLE%20clips%3B--", 400),
    ("/api/clips?where=no-equals-sign", 400),
    ("/api/clips?" + "&".join(["where=subject%3D7"] * 2000), 400),   # was a 503 (SQLite depth)
    ("/api/clips/%00", 404),
]

#: SQL-looking searches and filters are plain data: (query, clips it must return)
AS_DATA = [
    ("q=%27%20OR%201%3D1%20--", []),
    ("q=%25", []),                         # not a LIKE wildcard
    ("q=_", ["05_11", "07_01", "09_06"]),  # a plain underscore, in every CMU name
    ("q=walk%27%3B%20DROP%20TABLE%20clips%3B--", []),
    ("where=" + urllib.parse.quote("subject=7' OR '1'='1"), []),
    ("where=" + urllib.parse.quote("name=07_01' --"), []),
    ("where=" + urllib.parse.quote("description') OR 1=1 --=walk"), []),
    ("where=" + urllib.parse.quote('x"y=1'), []),
    ("where=" + urllib.parse.quote("id=99999999999999999999"), []),   # was a 500 (overflow)
    ("where=" + urllib.parse.quote("a\x00b=1"), []),                   # was a 503
    ("where=" + urllib.parse.quote("subject=7"), ["07_01"]),
]


def test_hostile_requests_get_a_4xx_or_are_plain_data(server):
    host, port, clips, store, log = server
    for path, status in HOSTILE:
        got, headers, body = request(host, port, path)
        assert got == status, (path, got, body[:300])
        answer = json.loads(body)
        assert set(answer) == {"error", "message"} and answer["message"], (path, answer)
        for leak in (b"Traceback", b"root:x:", b"archive_id", os.fsencode(store)):
            assert leak not in body, (path, body[:300])
    for query, names in AS_DATA:
        got, _, body = request(host, port, f"/api/clips?{query}")
        assert got == 200, (query, body[:300])
        answer = json.loads(body)
        assert sorted(c["name"] for c in answer["clips"]) == names and answer["total"] == 3, query
    # another method, another host name (a page elsewhere rebinding DNS to us)
    assert request(host, port, "/api/clips", method="POST")[0] == 405
    assert request(host, port, "/api/clips", headers={"Host": "evil.example"})[0] == 400
    # and the server is unharmed: every clip still there, answers as before
    got, _, body = request(host, port, "/api/clips")
    assert got == 200 and sorted(c["name"] for c in json.loads(body)["clips"]) == sorted(clips)
    assert "Traceback" not in "".join(log)


@pytest.fixture
def any_catalogue(server, request, tmp_path):
    """The server's SQLite archive, or the same clips on a PostgreSQL catalogue."""
    if request.param == "sqlite":
        return server[3], server[2]
    url = request.getfixturevalue("pg_url")
    store = tmp_path / "pg-archive"
    with Archive.init(store, db_url=url) as archive:
        assert archive.ingest([FIXTURES / f"{n}.amc" for n in CLIPS], meta=SHEET).ok
    return store, server[2]


@pytest.mark.parametrize("any_catalogue", ["sqlite", "postgresql"], indirect=True)
def test_sql_and_odd_strings_in_where_and_names_are_plain_data(any_catalogue, capsys):
    from bmsdb_cli.main import main
    store, clips = any_catalogue
    for where in ("name=x' OR '1'='1", "subject=7 OR 1=1", "description=walk'; DROP TABLE clips; --",
                  "'; DROP TABLE clips; --=1", "id=99999999999999999999999", 'x"y=1', "a\\b=1"):
        assert main(["--store", os.fspath(store), "ls", "--where", where, "--json"]) == 0, where
        assert json.loads(capsys.readouterr().out) == [], where
    assert main(["--store", os.fspath(store), "ls", "--where", "frames=1 OR 1=1"]) == 2
    assert "frames takes a number" in capsys.readouterr().err
    assert main(["--store", os.fspath(store), "show", "07_01' OR '1'='1"]) == 3
    # NUL cannot come from a command line, but can from Python or a URL: it
    # matches nothing (PostgreSQL's driver refused it with a ValueError)
    with Archive.open(store) as archive:
        for where in ([("name", "07_01\x00")], [("description\x00", "walk")],
                      [("description", "walk\x00")]):
            assert archive.list_clips(where) == [], where
        with pytest.raises(BmsdbError, match="no clip named"):
            archive.load_clip("07_01\x00")
        assert sorted(r["name"] for r in archive.list_clips()) == sorted(clips)
