"""The browser's families page (issue 15) on a small real archive: CMU salsa
clips with one phrase planted plainly, mirrored at 0.8× and reversed
(tests/planted_recurrences.py) and a real walk (07_01), found by ``discover``.

The JSON API against the library's own family documents (list, filters, one
family, a clip's families, the relation table, bad requests), then the pages in
headless Chromium when it is installed: the list, a family's member cards with
their stick figures and spectra playing together, and the clip page's families.
"""
from __future__ import annotations

import shutil
import time

import pytest

from bmsdb.archive import Archive
from bmsdb.discovery import DiscoveryParams, discover, family, family_list, last_run
from bmsdb.recurrence import RELATION_TABLE, RELATIONS
from bmsdb.web import open_app
from bmsdb.web.testing import background_server, chromium_missing, headless_chromium, wait_for
from conftest import FIXTURES, ROOT
from planted_recurrences import COPIES, planted_clips
from test_web_api import assert_refused, get_json

pytest.importorskip("starlette")
from starlette.testclient import TestClient  # noqa: E402

#: the planted clips used: plain twice, mirrored re-timed, reversed (source frames at 60 fps)
PLANTED = ("origin", "plain", "mirror-slow", "backwards")
ARTIFACTS = ROOT / "test-artifacts"


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    folder = tmp_path_factory.mktemp("families")
    source = folder / "in"
    source.mkdir()
    for clip, _ in planted_clips():
        if clip.name in PLANTED:
            clip.write(source / f"{clip.name}.amc")
    shutil.copy(FIXTURES / "60.asf", source / "60.asf")
    root = folder / "archive"
    with Archive.init(root) as archive:
        assert archive.ingest([source / f"{n}.amc" for n in PLANTED], asf=source / "60.asf", fps=60).ok
        assert archive.ingest([FIXTURES / "07_01.amc"], asf=FIXTURES / "07.asf").ok
        discover(archive, DiscoveryParams())
    return root


@pytest.fixture(scope="module")
def archive(store):
    with Archive.open(store) as a:
        yield a


@pytest.fixture(scope="module")
def client(store):
    with TestClient(open_app(store, warm=False)) as c:
        yield c


def planted_family(families):
    found = [f for f in families if {m["clip"] for m in f["members"]} >= set(PLANTED)]
    assert len(found) == 1, families
    return found[0]


# ---- the JSON API -----------------------------------------------------------------------
def test_the_list_is_the_library_list_with_its_run(client, archive):
    data = get_json(client, "/api/families")
    assert data["families"] == family_list(archive) and data["count"] == len(data["families"])
    assert data["run"] == last_run(archive) and data["run"]["figures"]["clips"] == 5
    # the planted phrase: one family, every copy in it, related to the first as planted
    planted = planted_family(data["families"])
    first = RELATIONS[COPIES[planted["members"][0]["clip"]][0]]
    for m in planted["members"]:
        copy = RELATIONS[COPIES[m["clip"]][0]]
        want = next(r.name for r in RELATION_TABLE if r.mirrored == (copy.mirrored != first.mirrored)
                    and r.reversed == (copy.reversed != first.reversed))
        assert m["relation"] == want, m
        assert m["start_s"] == pytest.approx(m["start"] / 60, abs=1e-3)
    assert set(planted["relations"]) == {m["relation"] for m in planted["members"]}


def test_filters_are_the_library_filters(client, archive):
    for query, kwargs in (("relation=mirrored", {"relation": "mirrored"}),
                          ("relation=mirrored-reversed", {"relation": "mirrored-reversed"}),
                          ("relation=plain&min_members=3", {"relation": "plain", "min_members": 3}),
                          ("min_members=4", {"min_members": 4}),
                          ("min_members=99", {"min_members": 99}),
                          ("clip=origin", {"clip": "origin"}),
                          ("clip=07_01", {"clip": "07_01"}),
                          ("clip=backwards&relation=reversed", {"clip": "backwards", "relation": "reversed"})):
        data = get_json(client, f"/api/families?{query}")
        assert data["families"] == family_list(archive, **kwargs), query
        for f in data["families"]:
            assert f["size"] >= kwargs.get("min_members", 2)
            assert "relation" not in kwargs or kwargs["relation"] in {m["relation"] for m in f["members"]}
            assert "clip" not in kwargs or kwargs["clip"] in {m["clip"] for m in f["members"]}
    assert get_json(client, "/api/families?min_members=99")["families"] == []
    planted = planted_family(family_list(archive))
    assert planted["id"] in {f["id"] for f in get_json(client, "/api/families?relation=mirrored")["families"]}
    assert get_json(client, "/api/families?clip=mirror-slow")["filters"]["clip"] == "mirror-slow"


@pytest.mark.parametrize("query,status", [("relation=sideways", 400), ("min_members=0", 400),
                                          ("min_members=two", 400), ("clip=no_such_clip", 404),
                                          ("clip=..%2Fcatalogue.sqlite", 404)])
def test_bad_list_requests(client, query, status):
    assert_refused(client, f"/api/families?{query}", status)


def test_one_family_and_unknown_ids(client, archive):
    for f in family_list(archive):
        one = get_json(client, f"/api/families/{f['id']}")
        assert one == family(archive, f["id"]) == f
    unknown = max(f["id"] for f in family_list(archive)) + 1000
    assert assert_refused(client, f"/api/families/{unknown}", 404)["error"] == "NotFoundError"
    for bad in ("0", "-1", "99999999999999999999999"):
        assert_refused(client, f"/api/families/{bad}", 404)
    assert_refused(client, "/api/families/abc", 400)


def test_a_clips_families_in_its_document(client, archive):
    for name in PLANTED + ("07_01",):
        expected = family_list(archive, 1, clip=name)
        info = get_json(client, f"/api/clips/{name}")
        assert [f["id"] for f in info["families"]] == [f["id"] for f in expected]
        assert get_json(client, f"/api/clips/{name}/families")["families"] == info["families"]
        for got, want in zip(info["families"], expected):
            facts = ("size", "length_s", "relations")
            assert [got[k] for k in facts] == [want[k] for k in facts]
            assert got["first"] == want["members"][0]
            assert got["here"] == [{**m, "index": k} for k, m in enumerate(want["members"]) if m["clip"] == name]
            assert got["here"]
    origin = get_json(client, "/api/clips/origin")["families"]
    assert planted_family(family_list(archive))["id"] in {f["id"] for f in origin}
    assert_refused(client, "/api/clips/no_such_clip/families", 404)


def test_the_relation_table_is_the_librarys(client):
    table = get_json(client, "/api/relations")["relations"]
    assert table == [{"code": r.code, "name": r.name, "mirrored": r.mirrored, "reversed": r.reversed,
                      "help": r.help} for r in RELATION_TABLE]


def test_an_archive_discovery_never_ran_on(tmp_path):
    with Archive.init(tmp_path / "a") as archive:
        assert archive.ingest([FIXTURES / "09_06.amc"], asf=FIXTURES / "09.asf").ok
    with TestClient(open_app(tmp_path / "a")) as c:
        data = get_json(c, "/api/families")
        assert data["families"] == [] and data["count"] == 0 and data["run"] is None
        assert get_json(c, "/api/clips/09_06")["families"] is None
        assert_refused(c, "/api/families/1", 404)


def test_the_page_and_its_assets_and_the_navigation(client):
    import re
    r = client.get("/families")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    for asset in re.findall(r'(?:src|href)="([^"]+)"', r.text):
        assert asset.startswith("/static/") or asset == "/", asset
        assert client.get(asset).status_code == 200, asset
    # the main navigation is put in every page's header by common.js
    assert '["/families", "Families"]' in client.get("/static/common.js").text
    for page in ("/", "/clip/origin", "/families"):
        assert '<script src="/static/common.js"></script>' in client.get(page).text, page


# ---- in a real browser ---------------------------------------------------------------------
missing = chromium_missing()
needs_browser = pytest.mark.skipif(missing is not None, reason=f"no headless browser: {missing}")


@pytest.fixture(scope="module")
def site(store):
    with background_server(open_app(store)) as url:
        yield url


@pytest.fixture(scope="module")
def browser():
    with headless_chromium(1400, 1300) as driver:
        driver.set_script_timeout(30)
        yield driver


def shot(driver, name):
    ARTIFACTS.mkdir(exist_ok=True)
    driver.save_screenshot(str(ARTIFACTS / f"{name}.png"))


#: Pixels of a canvas in the left (blue) and right (red-orange) limbs' ink, and
#: bright ones (a spectrum's red, cyan or white).
INK = """
const c = arguments[0], d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
let left = 0, right = 0, bright = 0;
for (let k = 0; k < d.length; k += 4) {
  const r = d[k], g = d[k + 1], b = d[k + 2];
  if (b - r > 60) left++;
  if (r - b > 60) right++;
  if (Math.max(r, g, b) > 120) bright++;
}
return [left, right, bright];"""


@needs_browser
def test_families_page_members_side_by_side_playing_together(browser, site, archive):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select
    families = family_list(archive)
    planted = planted_family(families)
    browser.get(site + "/")   # the main navigation leads to the families page
    wait_for(browser, "document.querySelector('header nav.nav a[href=\"/families\"]')", what="navigation")
    browser.find_element(By.CSS_SELECTOR, "header nav.nav a[href='/families']").click()
    wait_for(browser, "document.body.dataset.ready === '1' && location.pathname === '/families'", what="the list")
    current = browser.find_element(By.CSS_SELECTOR, "header nav.nav a[aria-current='page']")
    assert current.text == "Families"
    rows = browser.find_elements(By.CSS_SELECTOR, "#families tbody tr")
    assert [int(r.get_attribute("data-family")) for r in rows] == [f["id"] for f in families]
    assert browser.find_element(By.ID, "run").text.startswith("found ")
    # the relation filter's choices come from the server's table
    options = [o.get_attribute("value") for o in browser.find_elements(By.CSS_SELECTOR, "#relation option")]
    assert options == [""] + [r.name for r in RELATION_TABLE]
    Select(browser.find_element(By.ID, "relation")).select_by_value("mirrored")
    wait_for(browser, "[...document.querySelectorAll('#families tbody tr')].map(r => +r.dataset.family).join() === "
             f"'{','.join(str(f['id']) for f in family_list(archive, relation='mirrored'))}'", what="relation filter")
    Select(browser.find_element(By.ID, "relation")).select_by_value("")
    wait_for(browser, f"document.querySelectorAll('#families tbody tr').length === {len(families)}", what="all again")

    # click the planted family: its members side by side
    browser.find_element(By.CSS_SELECTOR, f"#families tr[data-family='{planted['id']}'] td:nth-child(2)").click()
    wait_for(browser, f"document.body.dataset.family === '{planted['id']}'", what="the family's cards")
    cards = browser.find_elements(By.CSS_SELECTOR, "#members article.member")
    assert len(cards) == planted["size"]
    for card, m in zip(cards, planted["members"]):
        assert card.get_attribute("data-clip") == m["clip"] and card.get_attribute("data-relation") == m["relation"]
        text = card.text
        assert m["clip"] in text and f"frames {m['start']}–{m['end']}" in text and f"×{m['tempo']:.2f}" in text
        assert f"{m['distance_deg']:.1f}°" in text and f"{m['start_s']:.2f}–{m['end_s']:.2f} s" in text
        left, right, _ = browser.execute_script(INK, card.find_element(By.CSS_SELECTOR, "canvas.member-figure"))
        assert left > 40 and right > 40, (m["clip"], left, right)   # a stick figure: both sides' limbs
        *_, bright = browser.execute_script(INK, card.find_element(By.CSS_SELECTOR, "canvas.member-spectrum"))
        assert bright > 500, (m["clip"], bright)                      # its stretch of the spectrum
        assert int(card.get_attribute("data-frame")) == m["start"]
    shot(browser, "web-families")

    # one play/pause for all: every figure moves, each through its own interval
    figures = lambda: browser.execute_script(  # noqa: E731
        "return [...document.querySelectorAll('canvas.member-figure')].map(c => c.toDataURL())")
    before = figures()
    browser.find_element(By.ID, "play").click()
    wait_for(browser, "window.bmsdbFamilies.phase > 0.3", timeout=10, what="playing")
    browser.find_element(By.ID, "play").click()   # pause
    phase = browser.execute_script("return window.bmsdbFamilies.phase")
    after = figures()
    assert all(a != b for a, b in zip(before, after))
    frames = [int(c.get_attribute("data-frame")) for c in cards]
    for f, m in zip(frames, planted["members"]):
        assert m["start"] <= f < m["end"]
        assert abs((f - m["start"]) / (m["end"] - m["start"]) - phase) < 0.05   # all at the same point
    time.sleep(0.2)
    assert browser.execute_script("return window.bmsdbFamilies.phase") == phase   # paused
    shot(browser, "web-families-playing")
    assert not [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]


@needs_browser
def test_clip_page_lists_its_families_and_links_to_them(browser, site, archive):
    from selenium.webdriver.common.by import By
    expected = family_list(archive, 1, clip="07_01")
    browser.get(site + "/clip/07_01")
    wait_for(browser, "document.body.dataset.ready === '1'", what="clip page")
    wait_for(browser, "!document.getElementById('families-box').hidden", what="the families box")
    items = browser.find_elements(By.CSS_SELECTOR, "#families-list li")
    assert [int(li.get_attribute("data-family")) for li in items] == [f["id"] for f in expected]
    if expected:   # a member's button selects its stretch here
        here = [m for m in expected[0]["members"] if m["clip"] == "07_01"]
        items[0].find_elements(By.CSS_SELECTOR, "button.member-button")[-1].click()
        assert browser.execute_script("return page.selection") == [here[-1]["start"], here[-1]["end"]]
        shot(browser, "web-clip-families")
    browser.get(site + "/clip/origin")
    wait_for(browser, "document.querySelectorAll('#families-list li').length > 0", what="origin's families")
    planted = planted_family(family_list(archive))
    link = browser.find_element(By.CSS_SELECTOR, f"#families-list li[data-family='{planted['id']}'] a.family-link")
    link.click()
    wait_for(browser, f"document.body.dataset.family === '{planted['id']}'", what="the family from the clip page")
    assert browser.current_url.endswith(f"/families#family={planted['id']}")
    assert not [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
