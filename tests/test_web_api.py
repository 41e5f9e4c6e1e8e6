"""The browser's JSON API on an archive of the real fixture clips, through
Starlette's in-process test client: every endpoint against the library's own
numbers, bad requests (4xx JSON, never a traceback), no way out of the archive,
the caches, and the CLI command."""
from __future__ import annotations

import hashlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bmsdb.archive import Archive
from bmsdb.errors import NotFoundError
from bmsdb.motifs import MOTIFS, analyse_clip
from bmsdb.picture import stored_picture
from bmsdb.retrieval import clip_motifs, clips_with_motif, phrase_query
from bmsdb.spectra import anti_similarity, clip_states, equivalent_angle, similarity
from bmsdb.store.hdf5 import read_stored_spectra
from bmsdb.web import allowed_hosts_for, open_app
from bmsdb.web.app import STATIC, create_app
from bmsdb.web.cache import ByteBudgetLRU
from bmsdb.web.service import BrowserService
from bmsdb.web.testing import free_port
from conftest import FIXTURES

pytest.importorskip("starlette")
from starlette.testclient import TestClient  # noqa: E402

SHEET = FIXTURES / "cmu-mocap-index.tsv"
CLIPS = ("05_11", "07_01", "09_06", "60_10")


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("web") / "archive"
    with Archive.init(root) as archive:
        report = archive.ingest([FIXTURES], meta=SHEET)
        assert report.ok, report.to_dict()
        archive.rebuild_index()
    return root


@pytest.fixture(scope="module")
def client(store):
    with TestClient(open_app(store, warm=False), raise_server_exceptions=True) as c:
        yield c


@pytest.fixture(scope="module")
def archive(store):
    with Archive.open(store) as a:
        yield a


def get_json(client, url, status=200):
    r = client.get(url)
    assert r.status_code == status, (url, r.status_code, r.text)
    assert r.headers["content-type"].startswith("application/json")
    return r.json()


def assert_refused(client, url, status):
    """A 4xx with a JSON error and message, and no Python in it."""
    r = client.get(url)
    assert r.status_code == status, (url, r.status_code, r.text)
    body = r.json()
    assert set(body) == {"error", "message"} and body["message"], body
    assert "Traceback" not in r.text and 'File "' not in r.text
    return body


# ---- pages and assets ------------------------------------------------------------------
def test_pages_and_their_assets_come_from_the_package(client):
    for page in ("/", "/clip/07_01"):
        r = client.get(page)
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
        for asset in re.findall(r'(?:src|href)="([^"]+)"', r.text):
            assert asset.startswith("/static/") or asset == "/", asset
            assert client.get(asset).status_code == 200, asset


def test_no_asset_reaches_outside_the_server():
    """No CDN, no web font, no absolute URL: the page works with no internet."""
    for path in STATIC.iterdir():
        text = path.read_text()
        assert not re.search(r"https?://|//cdn|@import|url\(", text), path.name


# ---- the archive page's listing --------------------------------------------------------
def test_clips_list_metadata_duration_and_no_server_paths(client):
    data = get_json(client, "/api/clips")
    assert [c["name"] for c in data["clips"]] == sorted(CLIPS)
    assert data["count"] == data["total"] == 4
    walk = next(c for c in data["clips"] if c["name"] == "07_01")
    assert walk["frames"] == 316 and walk["fps"] == 120.0
    assert walk["duration_s"] == pytest.approx(316 / 120, abs=1e-6)
    assert walk["metadata"]["description"] == "walk"
    assert "source" not in walk and "h5_path" not in walk
    assert "description" in data["metadata_keys"] and "walk" in data["metadata_keys"]["description"]
    assert "anti_phase" in data["motifs"]


def test_clips_search_and_metadata_filter(client):
    names = lambda url: [c["name"] for c in get_json(client, url)["clips"]]  # noqa: E731
    assert names("/api/clips?q=walk") == ["07_01"]
    assert names("/api/clips?q=SALSA") == ["60_10"]          # descriptions, any case
    assert names("/api/clips?q=09_") == ["09_06"]             # names
    assert names("/api/clips?where=description=run") == ["09_06"]
    assert names("/api/clips?where=subject=7") == ["07_01"]
    assert names("/api/clips?q=dance&where=subject=60") == ["60_10"]
    assert names("/api/clips?q=nothing-like-this") == []


def test_motif_labels_and_filter_from_the_catalogue(client, archive):
    data = get_json(client, "/api/clips")
    assert data["pending"] == 0
    walk = next(c for c in data["clips"] if c["name"] == "07_01")
    stored = clip_motifs(archive, "07_01")["motifs"]
    assert [m["motif"] for m in walk["motifs"]] == [m for m in MOTIFS if m in {s["motif"] for s in stored}]
    assert sum(m["count"] for m in walk["motifs"]) == len(stored)
    for motif in ("anti_phase", "stillness"):
        having = {c["name"] for c in get_json(client, f"/api/clips?motif={motif}")["clips"]}
        assert having == {c["clip"] for c in clips_with_motif(archive, motif)}
    assert "07_01" in {c["name"] for c in get_json(client, "/api/clips?motif=anti_phase&q=walk")["clips"]}


# ---- one clip ---------------------------------------------------------------------------
def test_clip_record_and_skeleton(client):
    info = get_json(client, "/api/clips/07_01")
    assert info["name"] == "07_01" and info["frames"] == 316 and info["fps"] == 120.0
    bones, parents, twins = info["skeleton_bones"], info["parents"], info["bone_twins"]
    assert bones[0] == "root" and parents[0] == -1 and len(parents) == len(bones) == len(twins)
    assert all(0 <= p < k for k, p in enumerate(parents) if k)
    assert [twins[t] for t in twins] == list(range(len(bones)))
    assert bones[twins[bones.index("lfemur")]] == "rfemur"
    assert "source" not in info and "h5_path" not in info
    assert len(info["joints"]) == 15


def test_spectrum_pictures_are_the_library_pictures(client, archive):
    for view in ("triangle", "square"):
        meta = get_json(client, f"/api/clips/07_01/spectrum?view={view}")
        r = client.get(f"/api/clips/07_01/spectrum.png?view={view}")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        image = Image.open(io.BytesIO(r.content))
        assert image.size == (meta["width"], meta["height"])
        x0, y0, x1, y1 = meta["box"]
        assert 0 < x0 < x1 <= meta["width"] and 0 < y0 < y1 <= meta["height"]
        # drawn from the clip file's stored coarse level
        stored = read_stored_spectra(archive.clip_path("07_01"))
        assert meta["block"] == stored.block and meta["frames"] == 316 and meta["view"] == view
        assert json.loads(image.text["bmsdb"])["box"] == meta["box"]
        expected = stored_picture(stored, view=view, clip="07_01")
        assert np.array_equal(np.asarray(image.convert("RGB")), np.asarray(expected.image))


def test_spectrum_contrast_and_bad_views(client):
    dark = client.get("/api/clips/07_01/spectrum.png?view=square&theta_max=10").content
    light = client.get("/api/clips/07_01/spectrum.png?view=square&theta_max=60").content
    assert dark != light
    assert_refused(client, "/api/clips/07_01/spectrum.png?view=round", 400)
    assert_refused(client, "/api/clips/07_01/spectrum?view=", 400)
    for bad in ("abc", "0", "-5", "nan", "inf", "500"):
        assert_refused(client, f"/api/clips/07_01/spectrum.png?theta_max={bad}", 400)
    assert_refused(client, "/api/clips/no_such_clip/spectrum.png", 404)


def test_poses_json_and_bytes_are_the_clip_positions(client, archive):
    positions = archive.load_clip("07_01").positions
    data = get_json(client, "/api/clips/07_01/poses?start=10&end=40&step=10")
    assert data["frames"] == [10, 20, 30] and data["units"] == "m"
    assert np.allclose(np.array(data["positions"]), positions[10:40:10], atol=2e-4)
    assert data["parents"][0] == -1 and len(data["bones"]) == positions.shape[1]
    r = client.get("/api/clips/07_01/poses?format=f32")
    assert r.headers["content-type"] == "application/octet-stream"
    assert r.headers["x-bmsdb-frames"] == "316"
    got = np.frombuffer(r.content, "<f4").reshape(316, -1, 3)
    assert np.allclose(got, positions, atol=1e-5)
    r = client.get("/api/clips/07_01/poses?format=f32&max=100")   # a long clip, decimated
    assert (r.headers["x-bmsdb-step"], r.headers["x-bmsdb-frames"]) == ("4", "79")
    assert np.allclose(np.frombuffer(r.content, "<f4").reshape(79, -1, 3), positions[::4], atol=1e-5)
    assert get_json(client, "/api/clips/07_01/poses?start=100&max=10")["step"] == 22
    # the CMU convention the page draws by: Y up, metres (a person ~1.7 m tall)
    assert 1.4 < got[:, data["bones"].index("head"), 1].mean() < 2.0


@pytest.mark.parametrize("query", ["start=0&end=317", "start=100&end=100", "start=-1&end=5",
                                   "start=400", "step=0", "step=-2", "start=abc",
                                   "end=1.5", "format=xml", "max=0", "max=x"])
def test_poses_bad_ranges(client, query):
    assert_refused(client, f"/api/clips/07_01/poses?{query}", 400)


def test_distance_is_one_row_of_the_spectra(client, archive):
    walk, run = archive.load_clip("07_01"), archive.load_clip("09_06")
    s = clip_states(walk)
    z, zs = similarity(s.a), anti_similarity(s.a, twins=s.twins)
    for i, j in ((0, 0), (10, 75), (200, 40), (315, 315)):
        d = get_json(client, f"/api/clips/07_01/distance?i={i}&j={j}")
        assert d["z"] == pytest.approx(z[i, j], abs=1e-9)
        assert d["z_star"] == pytest.approx(zs[i, j], abs=1e-9)
        assert d["theta_deg"] == pytest.approx(float(equivalent_angle(1 - z[i, j])), abs=1e-3)
        assert d["t_i"] == pytest.approx(i / 120, abs=1e-4)
    assert get_json(client, "/api/clips/07_01/distance?i=5&j=5")["theta_deg"] == pytest.approx(0, abs=1e-3)
    c = clip_states(walk, run)
    zab, zsab = similarity(c.a, c.b), anti_similarity(c.a, c.b, twins=c.twins)
    d = get_json(client, "/api/clips/07_01/distance?i=100&j=50&vs=09_06")
    assert d["vs"] == "09_06"
    assert d["z"] == pytest.approx(zab[100, 50], abs=1e-9)
    assert d["z_star"] == pytest.approx(zsab[100, 50], abs=1e-9)


@pytest.mark.parametrize("query,status", [("i=1", 400), ("j=1", 400), ("i=316&j=0", 400),
                                          ("i=0&j=316", 400), ("i=-1&j=0", 400),
                                          ("i=1.5&j=2", 400), ("i=&j=2", 400),
                                          ("i=x&j=2", 400), ("i=1&j=200&vs=09_06", 400),
                                          ("i=1&j=2&vs=nope", 404),
                                          ("i=1&j=2&vs=../07_01", 404)])
def test_distance_bad_requests(client, query, status):
    assert_refused(client, f"/api/clips/07_01/distance?{query}", status)


def test_motifs_from_the_catalogue(client, archive):
    data = get_json(client, "/api/clips/09_06/motifs")
    assert data == {**clip_motifs(archive, "09_06"), "source": "catalogue"}
    assert_refused(client, "/api/clips/nope/motifs", 404)


def _without_stored_motifs(store: Path, to: Path) -> Path:
    """A copy of the archive whose catalogue holds no motifs (as one ingested
    before ingest stored them)."""
    from sqlalchemy import delete

    from bmsdb.store.models import MotifLabel, Segment
    shutil.copytree(store, to)
    with Archive.open(to) as archive:
        with archive.catalogue.session() as s:
            s.execute(delete(MotifLabel))
            s.execute(delete(Segment))
            s.commit()
    return to


def test_motifs_analysed_when_the_catalogue_has_none(store, tmp_path):
    """The server analyses a clip once when its page asks, or in the opt-in warm
    pass; the listing shows what is known meanwhile, never reading clip files."""
    bare = _without_stored_motifs(store, tmp_path / "bare")
    with Archive.open(bare) as archive:
        service = BrowserService(archive)
        with TestClient(create_app(service, warm=False, close_archive=False)) as c:
            listing = get_json(c, "/api/clips")
            assert listing["unanalysed"] == 4 and listing["pending"] == 0
            assert all(x["motifs"] is None and not x["motifs_pending"] for x in listing["clips"])
            assert get_json(c, "/api/clips?motif=stillness")["clips"] == []
            data = get_json(c, "/api/clips/09_06/motifs")
            expected = analyse_clip(archive.load_clip("09_06")).to_dict()
            assert data["source"] == "analysis"
            assert data["segments"] == expected["segments"] and data["motifs"] == expected["motifs"]
            listing = get_json(c, "/api/clips")
            assert listing["unanalysed"] == 3
            run = next(x for x in listing["clips"] if x["name"] == "09_06")
            assert {m["motif"] for m in run["motifs"]} == {m["motif"] for m in expected["motifs"]}
            service.warm()
            assert get_json(c, "/api/clips")["unanalysed"] == 0 and len(service.analyses) == 4


# ---- paging: the catalogue filters, counts and pages ------------------------------------
def test_clip_pages_cover_the_listing_once_in_name_order(client):
    whole = [c["name"] for c in get_json(client, "/api/clips")["clips"]]
    first = get_json(client, "/api/clips?limit=3")
    assert [c["name"] for c in first["clips"]] == whole[:3]
    assert first["count"] == 4 and first["next_offset"] == 3 and first["limit"] == 3
    rest = get_json(client, "/api/clips?limit=3&offset=3")
    assert [c["name"] for c in rest["clips"]] == whole[3:] and rest["next_offset"] is None
    after = get_json(client, f"/api/clips?limit=2&after={whole[1]}")
    assert [c["name"] for c in after["clips"]] == whole[2:4]
    # a filtered page counts what passes the filter, not the page
    walk = get_json(client, "/api/clips?limit=1&q=_")
    assert len(walk["clips"]) == 1 and walk["count"] == 4 and walk["total"] == 4
    for bad in ("limit=0", "limit=100000", "offset=-1", "limit=x"):
        assert_refused(client, f"/api/clips?{bad}", 400)


def test_listing_filters_agree_with_a_scan_in_python(archive, client):
    """The SQL filters against the obvious loop over every row."""
    rows = archive.list_clips()
    for needle in ("walk", "DANCE", "0", "_", "%", "sal"):
        expected = sorted(r["name"] for r in rows
                          if needle.lower() in r["name"].lower()
                          or any(needle.lower() in str(v).lower() for v in r["metadata"].values()))
        got = [c["name"] for c in get_json(client, f"/api/clips?q={urllib.parse.quote(needle)}")["clips"]]
        assert got == expected, needle
    for motif in MOTIFS:
        expected = sorted({c["clip"] for c in clips_with_motif(archive, motif)})
        assert [c["name"] for c in get_json(client, f"/api/clips?motif={motif}")["clips"]] == expected


# ---- queries -----------------------------------------------------------------------------
def test_reflected_phrase_query_matches_the_library(client, archive):
    data = get_json(client, "/api/query/phrase?clip=07_01&start=40&end=100&reflected=true")
    expected = [h.to_dict() for h in phrase_query(archive, "07_01", 40, 100, reflected=True)]
    assert [{k: h[k] for k in expected[0]} for h in data["hits"]] == expected
    assert data["hits"] and all(h["reflected"] for h in data["hits"])
    first = data["hits"][0]
    assert first["start_s"] == pytest.approx(first["start"] / 120, abs=1e-3)
    assert data["query"] == {"clip": "07_01", "start": 40, "end": 100, "start_s": 0.333,
                             "end_s": 0.833, "reflected": True, "reversed": False,
                             "tempo": [0.8, 1.25], "top": 10}  # the default tempo range
    plain = get_json(client, "/api/query/phrase?clip=07_01&start=40&end=100&tempo=0.8-1.25&top=3")
    assert len(plain["hits"]) <= 3 and not any(h["reflected"] for h in plain["hits"])


@pytest.mark.parametrize("query,status", [
    ("start=40&end=100", 400),                              # no clip
    ("clip=07_01&end=100", 400),                            # no start
    ("clip=07_01&start=100&end=40", 400),
    ("clip=07_01&start=0&end=400", 400),
    ("clip=07_01&start=0&end=2", 400),                      # too short for the index
    ("clip=07_01&start=a&end=100", 400),
    ("clip=07_01&start=40&end=100&reflected=maybe", 400),
    ("clip=07_01&start=40&end=100&tempo=fast", 400),
    ("clip=07_01&start=40&end=100&tempo=0-1", 400),
    ("clip=07_01&start=40&end=100&tempo=2-1", 400),
    ("clip=07_01&start=40&end=100&top=0", 400),
    ("clip=07_01&start=40&end=100&top=100000", 400),
    ("clip=nope&start=40&end=100", 404),
])
def test_phrase_query_bad_requests(client, query, status):
    assert_refused(client, f"/api/query/phrase?{query}", status)


def test_a_path_is_never_read_as_a_clip(client):
    """phrase_query reads an AMC path when the name is not in the catalogue; the
    server looks names up first, so a path gets a 404 and no file is opened."""
    amc = os.fspath(FIXTURES / "07_01.amc")
    for url in (f"/api/query/phrase?clip={amc}&start=40&end=100",
                f"/api/cross?a={amc}&b=07_01", f"/api/cross.png?a=07_01&b={amc}",
                f"/api/clips/07_01/distance?i=1&j=1&vs={amc}"):
        assert_refused(client, url, 404)


def test_cross_spectrum(client):
    meta = get_json(client, "/api/cross?a=07_01&b=09_06")
    assert meta["clip"] == "07_01" and meta["vs"] == "09_06" and meta["view"] == "square"
    assert meta["frames"] == 316 and meta["vs_frames"] == 141
    r = client.get("/api/cross.png?a=07_01&b=09_06")
    assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert_refused(client, "/api/cross.png?a=07_01", 400)
    assert_refused(client, "/api/cross.png?a=07_01&b=nope", 404)
    assert_refused(client, "/api/cross.png?a=07_01&b=09_06&theta_max=-1", 400)


# ---- safety --------------------------------------------------------------------------------
@pytest.mark.parametrize("url", [
    "/api/clips/..%2F..%2Farchive.json",
    "/api/clips/..%2Fclips%2F07_01",
    "/api/clips/%2e%2e",
    "/api/clips/..",
    "/api/clips/%2Fetc%2Fpasswd/poses",
    "/api/clips/07_01%00/motifs",
    "/static/%2e%2e/app.py",
    "/static/%2e%2e/%2e%2e/%2e%2e/archive.json",
    "/static/..%2F..%2Fweb%2Fapp.py",
    "/static//etc/passwd",
    "/api/query/phrase?clip=../clips/07_01&start=40&end=100",
    "/api/cross.png?a=..%2F07_01&b=07_01",
    "/nothing/here",
    "/api/unknown",
])
def test_no_request_reads_outside(client, url):
    r = client.get(url)
    assert r.status_code in (400, 404), (url, r.status_code)
    assert r.json()["message"]
    for secret in ("archive_id", "root:x:", "def create_app", "from __future__"):
        assert secret not in r.text


def test_only_reading_methods(client):
    for method in ("post", "put", "delete"):
        r = getattr(client, method)("/api/clips/07_01")
        assert r.status_code == 405 and r.json()["error"] == "MethodNotAllowed"


def test_requests_leave_the_archive_unchanged(store, client):
    def digest():
        out = {}
        for path in sorted(store.rglob("*")):
            if path.is_file() and not path.name.endswith(("-wal", "-shm", ".lock")):
                rel = os.fspath(path.relative_to(store))
                out[rel] = None if rel.startswith("catalogue") else hashlib.sha256(path.read_bytes()).hexdigest()
        return out
    before = digest()
    for url in ("/api/clips", "/api/clips/60_10", "/api/clips/60_10/spectrum.png",
                "/api/clips/60_10/motifs", "/api/query/phrase?clip=60_10&start=0&end=100",
                "/api/cross.png?a=60_10&b=05_11"):
        assert client.get(url).status_code == 200
    assert digest() == before


def test_loopback_server_refuses_other_host_names(store):
    assert allowed_hosts_for("127.0.0.1") and allowed_hosts_for("0.0.0.0") is None
    app = open_app(store, warm=False, allowed_hosts=allowed_hosts_for("127.0.0.1"))
    with TestClient(app, base_url="http://127.0.0.1:8765") as c:
        assert c.get("/api/status").status_code == 200
        assert c.get("/api/status", headers={"host": "attacker.example"}).status_code == 400


def test_an_archive_without_index_says_how_to_make_one(tmp_path):
    with Archive.init(tmp_path / "a") as archive:
        archive.ingest([FIXTURES / "09_06.amc"], meta=SHEET)
        shutil.rmtree(archive.index_folder)  # the index is a cache: gone, say so
    with TestClient(open_app(tmp_path / "a", warm=False)) as c:
        body = assert_refused(c, "/api/query/phrase?clip=09_06&start=0&end=60", 503)
        assert "index rebuild" in body["message"]
        assert c.get("/api/clips/09_06/spectrum.png").status_code == 200


# ---- caching ----------------------------------------------------------------------------
def test_warm_pass_fills_the_caches_and_they_are_reused(store):
    with Archive.open(store) as archive:
        service = BrowserService(archive)
        service.warm()
        state = service.status()
        assert {k: state["warm"][k] for k in ("state", "done", "total")} == \
            {"state": "done", "done": 8, "total": 8}
        assert state["cache"]["clips"] == 4
        first = service.spectrum("60_10", "triangle")
        assert service.spectrum("60_10", "triangle") is first          # served from memory
        assert service.view("60_10").means is not None
        listing = service.list_clips()
        assert listing["pending"] == 0


def test_cache_keeps_to_its_byte_budget(store):
    lru = ByteBudgetLRU(100, len)
    lru.put("a", b"x" * 60)
    lru.put("b", b"x" * 30)
    assert lru.get("a") is not None            # a is now the most recent
    lru.put("c", b"x" * 30)
    assert "b" not in lru and "a" in lru and "c" in lru and lru.nbytes == 90
    lru.put("huge", b"x" * 500)                # never the one just put
    assert list(lru._items) == ["huge"]
    with Archive.open(store) as archive:
        service = BrowserService(archive, cache_bytes=1 << 20)   # ~one small clip
        for name in CLIPS:
            service.spectrum(name, "square")
        assert len(service.views) < len(CLIPS)
        assert service.views.nbytes <= (1 << 20) or len(service.views) == 1


def test_app_over_an_open_service_in_many_threads(store):
    """Hovers, pictures and queries at once (the server runs endpoints in threads)."""
    from concurrent.futures import ThreadPoolExecutor
    with Archive.open(store) as archive:
        service = BrowserService(archive)
        with TestClient(create_app(service, warm=True, close_archive=False)) as c:
            urls = ([f"/api/clips/60_10/distance?i={k}&j={2 * k}" for k in range(40)]
                    + ["/api/clips/05_11/spectrum.png", "/api/cross.png?a=05_11&b=60_10",
                       "/api/clips"]
                    # one clip's states built once while several queries want them
                    + [f"/api/query/phrase?clip=05_11&start={k}&end={k + 100}" for k in range(6)])
            with ThreadPoolExecutor(8) as pool:
                codes = list(pool.map(lambda u: c.get(u).status_code, urls))
        assert codes == [200] * len(urls)


def test_the_pose_index_is_opened_once_and_again_when_it_changes(store, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(store, copy)
    with Archive.open(copy) as archive:
        service = BrowserService(archive)
        first = [service.phrase("07_01", 40, 100)["hits"] for _ in range(3)]
        assert service.pose_index.openings == 1 and first[0] == first[1] == first[2]
        expected = [h.to_dict() for h in phrase_query(archive, "07_01", 40, 100)]
        assert [{k: h[k] for k in expected[0]} for h in first[0]] == expected
        archive.rebuild_index()                       # new index files: opened anew
        assert service.phrase("07_01", 40, 100)["hits"] == first[0]
        assert service.pose_index.openings == 2
        archive.remove("60_10")                       # the catalogue changed: the index follows
        hits = service.phrase("07_01", 40, 100)["hits"]
        assert "60_10" not in {h["clip"] for h in hits} and service.pose_index.openings == 3
        service.close()


def test_a_full_heavy_queue_answers_503_with_retry_after(store):
    import threading

    from bmsdb.web.service import HeavyPool, ServerBusy
    release = threading.Event()
    pool = HeavyPool(workers=1, queue_limit=1, timeout=0.5)
    with Archive.open(store) as archive:
        service = BrowserService(archive, pool=pool)
        with TestClient(create_app(service, close_archive=False)) as c:
            def busy_worker():   # its caller gives up after the timeout; the job runs on
                try:
                    pool.run(release.wait)
                except ServerBusy:
                    pass

            blocker = threading.Thread(target=busy_worker, daemon=True)
            blocker.start()                                   # the one worker, busy
            while pool.stats["in_flight"] < 1:
                time.sleep(0.01)
            outcome = []

            def queued():        # waits behind the busy worker until its timeout
                try:
                    outcome.append(pool.run(lambda: 1))
                except ServerBusy as exc:
                    outcome.append(exc)

            waiting = threading.Thread(target=queued, daemon=True)
            waiting.start()                                   # the one queue place, taken
            while pool.stats["in_flight"] < 2:
                time.sleep(0.01)
            r = c.get("/api/query/phrase?clip=07_01&start=40&end=100")
            assert r.status_code == 503 and r.headers["retry-after"] == "1"
            assert r.json()["error"] == "ServerBusy" and "busy" in r.json()["message"]
            # light requests are not behind the heavy ones
            assert c.get("/api/clips/07_01/distance?i=1&j=2").status_code == 200
            waiting.join(5)                                   # it timed out: answered 503
            assert isinstance(outcome[0], ServerBusy) and "longer than" in outcome[0].message
            assert pool.stats["timed_out"] >= 1 and pool.stats["refused"] >= 1
            release.set()
            blocker.join(5)
            assert c.get("/api/query/phrase?clip=07_01&start=40&end=100").status_code == 200


def test_the_server_starts_without_reading_clip_files(store, monkeypatch):
    """No warm-up: start-up (its background preparation of code, readers
    included, run to the end) and the archive page open no clip file; a clip
    page opens only its own."""
    from bmsdb.store import hdf5
    opened = []
    original = hdf5.ClipFile.__init__

    def counting(self, path, *args, **kwargs):
        opened.append(Path(path).stem)
        return original(self, path, *args, **kwargs)

    monkeypatch.setattr(hdf5.ClipFile, "__init__", counting)
    with TestClient(open_app(store)) as c:
        deadline = time.monotonic() + 60
        while not get_json(c, "/api/status")["warm"]["prepared"]:
            assert time.monotonic() < deadline, "the server's preparation did not finish"
            time.sleep(0.05)
        get_json(c, "/api/clips")
        get_json(c, "/api/clips?motif=anti_phase&q=walk&limit=2")
        assert opened == []
        assert c.get("/api/clips/09_06/spectrum.png").status_code == 200
        assert set(opened) == {"09_06"}


# ---- the command -----------------------------------------------------------------------
def test_bmsdb_serve_runs_and_answers(store):
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "bmsdb_cli", "--store", os.fspath(store), "serve",
                             "--port", str(port), "--no-warm"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/status", timeout=2) as r:
                    assert json.load(r)["clips"] == 4
                    break
            except OSError:
                assert proc.poll() is None, proc.communicate()
                assert time.monotonic() < deadline, "bmsdb serve did not start"
                time.sleep(0.2)
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=20)
    assert f"http://127.0.0.1:{port}/" in err


def test_bmsdb_serve_without_an_archive(tmp_path, capsys):
    from bmsdb_cli.main import main
    assert main(["--store", os.fspath(tmp_path / "none"), "serve"]) == 3
    assert "no archive" in capsys.readouterr().err


def test_clip_facts_are_asked_once_a_second_and_a_removed_clip_is_refused(store, tmp_path, monkeypatch):
    """Every request names a clip; the catalogue is asked again only after
    FACTS_TTL_S, and a clip removed meanwhile still answers 404, not a crash."""
    from bmsdb.web import service as service_module
    copy = tmp_path / "copy"
    shutil.copytree(store, copy)
    with Archive.open(copy) as archive:
        service = BrowserService(archive)
        asked = []
        real = archive.catalogue.clip_facts
        monkeypatch.setattr(archive.catalogue, "clip_facts", lambda n: asked.append(n) or real(n))
        first = service.key("60_10")
        assert service.key("60_10") == first and asked == ["60_10"]
        clock = [time.monotonic()]
        monkeypatch.setattr(service_module.time, "monotonic", lambda: clock[0])
        clock[0] += service_module.FACTS_TTL_S + 0.01
        assert service.key("60_10") == first and asked == ["60_10", "60_10"]
        archive.remove("60_10")
        with pytest.raises(NotFoundError):
            service.describe("60_10")          # still trusted, but its row is gone
        clock[0] += service_module.FACTS_TTL_S + 0.01
        with pytest.raises(NotFoundError):
            service.key("60_10")
        service.close()
