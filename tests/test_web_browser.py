"""The archive in a real headless browser: Debian's Chromium driven by Selenium
through Debian's chromedriver, against the server on a free loopback port.

Opens the archive page, filters it, opens a clip, clicks points of the spectrum
(the pose view must change), selects a stretch on the motif timeline, runs a
reflected query (hits must appear), opens a hit's cross-spectrum and a hit's
place. Screenshots go to test-artifacts/; the page's own timings are printed.
"""
from __future__ import annotations

import statistics
import time
from pathlib import Path

import pytest

from bmsdb.archive import Archive
from bmsdb.web import open_app
from bmsdb.web.testing import background_server, chromium_missing, headless_chromium, wait_for
from conftest import FIXTURES, ROOT

ARTIFACTS = ROOT / "test-artifacts"

missing = chromium_missing()
pytestmark = pytest.mark.skipif(missing is not None, reason=f"no headless browser: {missing}")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    store = tmp_path_factory.mktemp("browser") / "archive"
    with Archive.init(store) as archive:
        assert archive.ingest([FIXTURES], meta=FIXTURES / "cmu-mocap-index.tsv").ok
        archive.rebuild_index()
    with background_server(open_app(store)) as url:
        yield url


@pytest.fixture(scope="module")
def browser():
    with headless_chromium(1400, 1500) as driver:
        driver.set_script_timeout(30)
        yield driver


def shot(driver, name: str) -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    driver.save_screenshot(str(path))
    return path


def no_console_errors(driver):
    errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors


def pointer_at(driver, element, x, y):
    """Move the real pointer to (x, y) CSS pixels from the element's top left."""
    from selenium.webdriver.common.action_chains import ActionChains
    w, h = element.size["width"], element.size["height"]
    ActionChains(driver).move_to_element_with_offset(element, x - w / 2, y - h / 2).perform()


def spectrum_point(driver, fig, i, j):
    """Where frames (i, j) are in a spectrum picture, in CSS pixels of the image."""
    return driver.execute_script(
        "const f = page.figures[arguments[0]]; const p = pointOf(f, arguments[1], arguments[2]);"
        "return [p[0] * f.img.clientWidth / f.img.naturalWidth, p[1] * f.img.clientHeight / f.img.naturalHeight];",
        fig, i, j)


def poses_drawn(driver):
    return driver.execute_script(
        "return ['pose-i', 'pose-j', 'pose-m'].map(id => document.getElementById(id).toDataURL());")


def test_archive_page_lists_and_filters(browser, site):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select
    browser.get(site + "/")
    wait_for(browser, "document.querySelectorAll('#clips tbody tr').length === 4", what="four clips")
    wait_for(browser, "!document.querySelector('#clips .pending')", timeout=60, what="motif labels")
    rows = browser.find_elements(By.CSS_SELECTOR, "#clips tbody tr")
    assert [r.get_attribute("data-clip") for r in rows] == ["05_11", "07_01", "09_06", "60_10"]
    assert "walk" in rows[1].text and "2.6 s" in rows[1].text and "anti phase" in rows[1].text
    shot(browser, "web-archive")
    search = browser.find_element(By.ID, "q")
    search.send_keys("salsa")
    wait_for(browser, "document.querySelectorAll('#clips tbody tr').length === 1", what="search")
    assert browser.find_element(By.CSS_SELECTOR, "#clips tbody tr").get_attribute("data-clip") == "60_10"
    browser.find_element(By.ID, "clear").click()
    Select(browser.find_element(By.ID, "motif")).select_by_value("anti_phase")
    wait_for(browser, "[...document.querySelectorAll('#clips tbody tr')].every(r => r.textContent.includes('anti phase'))"
                      " && document.querySelectorAll('#clips tbody tr').length >= 1", what="motif filter")
    Select(browser.find_element(By.ID, "motif")).select_by_value("")
    Select(browser.find_element(By.ID, "meta-key")).select_by_value("description")
    Select(browser.find_element(By.ID, "meta-value")).select_by_value("run")
    wait_for(browser, "document.querySelectorAll('#clips tbody tr').length === 1"
                      " && document.querySelector('#clips tbody tr').dataset.clip === '09_06'", what="metadata filter")
    no_console_errors(browser)


def test_clip_page_spectrum_poses_query_and_cross(browser, site):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select
    browser.get(site + "/")
    wait_for(browser, "document.querySelector('#clips a.clip-link')", what="clip links")
    browser.find_element(By.CSS_SELECTOR, "tr[data-clip='07_01'] a.clip-link").click()
    wait_for(browser, "document.body.dataset.ready === '1'", what="clip page ready")
    wait_for(browser, "document.body.dataset.motifs === '1'", what="motif timeline")
    timings = browser.execute_script("return window.bmsdbTimings")
    assert browser.current_url.endswith("/clip/07_01")

    # the player: a figure is drawn, and scrubbing moves it
    player = browser.find_element(By.ID, "player")
    first = browser.execute_script("return document.getElementById('player').toDataURL()")
    browser.execute_script("setFrame(150)")
    assert browser.execute_script("return document.getElementById('player').toDataURL()") != first
    # a long clip's poses come decimated: the nearest sample stands for a frame
    same = browser.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "bmsdb.bytes(api + '/poses?format=f32&max=50').then(a => { const p = makePoses(page.info, a);"
        " const f = (q, t) => Array.from(q.frame(t)); done(p.step === 7 && p.frames === 316"
        " && JSON.stringify(f(p, 150)) === JSON.stringify(f(page.poses, 147))); });")
    assert same
    ActionChains(browser).click_and_hold(player).move_by_offset(80, 0).release().perform()  # turn the view
    assert browser.execute_script("return page.camera.yaw") != pytest.approx(browser.execute_script(
        "return page.poses.heading(0) + 0.6"))
    shot(browser, "web-clip")

    # click two points of the triangle view: the poses shown change
    tri = browser.find_element(By.ID, "tri")
    blank = poses_drawn(browser)
    x, y = spectrum_point(browser, "tri", 60, 130)
    pointer_at(browser, tri, x, y)
    ActionChains(browser).click().perform()
    wait_for(browser, "document.getElementById('compare').dataset.theta !== undefined", what="distance")
    i, j = (int(browser.find_element(By.ID, "compare").get_attribute(a)) for a in ("data-i", "data-j"))
    assert abs(i - 60) <= 1 and abs(j - 130) <= 1
    after_first = poses_drawn(browser)
    assert after_first != blank
    assert "θ(Ψᵢ, Ψⱼ)" in browser.find_element(By.ID, "distance").text
    x, y = spectrum_point(browser, "tri", 20, 220)
    pointer_at(browser, tri, x, y)
    ActionChains(browser).click().click().perform()  # release the pin, pin the new point
    wait_for(browser, "document.getElementById('compare').dataset.i === String(page.pair.i) && page.pair.i < 30",
             what="second point")
    after_second = poses_drawn(browser)
    assert after_second[0] != after_first[0] and after_second[1] != after_first[1]
    # hover on the square view too (unpinned)
    browser.execute_script("page.pinned = false")
    sq = browser.find_element(By.ID, "sq")
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", sq)
    x, y = spectrum_point(browser, "sq", 250, 90)
    pointer_at(browser, sq, x, y)
    # within one pixel's block of frames (pictures come from the stored coarse level)
    wait_for(browser, "page.pair && page.pair.fig === page.figures.sq && "
             "Math.abs(page.pair.i - 250) <= Math.max(1, page.figures.sq.meta.block)",
             what="square hover")
    browser.execute_script("window.scrollTo(0, 0)")
    shot(browser, "web-clip-poses")

    # select frames ~40..100 on the motif timeline by dragging, then a reflected query
    timeline = browser.find_element(By.ID, "timeline")
    width = timeline.size["width"]
    frames_across = browser.execute_script("return timelineScale().frames")
    x0, x1 = 40 / frames_across * width, 100 / frames_across * width
    pointer_at(browser, timeline, x0, 4)
    ActionChains(browser).click_and_hold().move_by_offset(int(x1 - x0), 0).release().perform()
    start, end = browser.execute_script("return page.selection")
    assert abs(start - 40) <= 3 and abs(end - 100) <= 3
    Select(browser.find_element(By.ID, "q-mode")).select_by_value("reflected")
    browser.find_element(By.ID, "q-run").click()
    wait_for(browser, "document.querySelectorAll('#hits tr.hit').length > 0", what="query hits")
    assert "reflected hit" in browser.find_element(By.ID, "q-status").text
    hits = browser.find_elements(By.CSS_SELECTOR, "#hits tr.hit")
    assert all(h.get_attribute("data-clip") for h in hits)

    # the cross-spectrum against the first hit's clip, hovered
    hits[0].find_element(By.CSS_SELECTOR, "button.cross-button").click()
    wait_for(browser, "document.getElementById('cross-box').dataset.loaded", what="cross-spectrum")
    cross = browser.find_element(By.ID, "cross")
    browser.execute_script("arguments[0].scrollIntoView({block: 'center'})", cross)
    x, y = spectrum_point(browser, "cross", 150, 100)
    browser.execute_script("page.pinned = false")
    pointer_at(browser, cross, x, y)
    wait_for(browser, "page.pair && page.pair.fig === page.figures.cross && Math.abs(page.pair.i - 150) <= 1",
             what="cross hover")
    shot(browser, "web-query")

    # through to a hit's place: its clip page with the stretch selected
    target = hits[0].get_attribute("data-clip"), int(hits[0].get_attribute("data-start"))
    browser.execute_script("window.scrollTo(0, 0)")
    hits[0].find_element(By.CSS_SELECTOR, "a.hit-link").click()
    wait_for(browser, f"page.selection && page.selection[0] === {target[1]} && page.frame === {target[1]}",
             what="the hit's place")
    assert f"/clip/{target[0]}" in browser.current_url
    no_console_errors(browser)

    stats = browser.execute_script("return window.bmsdbStats")
    print(f"\nclip page 07_01: spectrum {timings['spectrum']:.0f} ms, player {timings['player']:.0f} ms "
          f"after navigation; distance calls median {statistics.median(stats['distance']):.1f} ms "
          f"(n={len(stats['distance'])}); query {stats['query'][0]:.0f} ms")


def test_unknown_clip_page_says_so(browser, site):
    from selenium.webdriver.common.by import By
    browser.get(site + "/clip/no_such_clip")
    wait_for(browser, "!document.getElementById('error').hidden", what="error message")
    assert "no clip named" in browser.find_element(By.ID, "error").text


# ---- an archive of a few hundred generated clips --------------------------------------
GENERATED = 200


@pytest.fixture(scope="module")
def big_site(tmp_path_factory):
    """Clips made from the real fixture clips (slices, mirrored, re-timed,
    composed), ingested here; the server counts the clip files it opens."""
    from bmsdb.store import hdf5
    from bmsdb.web.testing import generated_clips
    folder = tmp_path_factory.mktemp("generated")
    names = generated_clips(FIXTURES, folder / "in", GENERATED)
    store = folder / "archive"
    with Archive.init(store) as archive:
        report = archive.ingest([folder / "in"], meta=folder / "in" / "sheet.tsv", workers=2)
        assert report.ok, report.to_dict()["failed"][:3]
    opened: list[str] = []
    original = hdf5.ClipFile.__init__

    def counting(self, path, *args, **kwargs):
        opened.append(Path(path).stem)
        return original(self, path, *args, **kwargs)

    hdf5.ClipFile.__init__ = counting
    try:
        with background_server(open_app(store)) as url:
            yield url, names, opened
    finally:
        hdf5.ClipFile.__init__ = original


def test_a_few_hundred_clips_page_filter_and_open(browser, big_site):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select
    url, names, opened = big_site
    assert opened == [], "the server read clip files before any clip page was asked for"
    browser.get_log("browser")   # what earlier tests left in the console
    started = time.perf_counter()
    browser.get(url + "/")
    wait_for(browser, "document.body.dataset.ready === '1'", what="first page")
    first_screen = time.perf_counter() - started
    rows = lambda: browser.find_elements(By.CSS_SELECTOR, "#clips tbody tr")  # noqa: E731
    assert len(rows()) == 100 and rows()[0].get_attribute("data-clip") == sorted(names)[0]
    assert f"of {GENERATED} clips" in browser.find_element(By.ID, "status").text
    # scrolling to the end of the list brings the next pages, in order, each once
    for shown in (200,):
        browser.execute_script("document.getElementById('list-end').scrollIntoView()")
        wait_for(browser, f"document.querySelectorAll('#clips tbody tr').length === {shown}",
                 what=f"{shown} rows")
    assert [r.get_attribute("data-clip") for r in rows()] == sorted(names)
    # filters answered by the server: the counts are the catalogue's
    browser.find_element(By.ID, "q").send_keys("salsa composed")
    wait_for(browser, "document.getElementById('status').textContent.startsWith('0 of')"
                      " || document.querySelectorAll('#clips tbody tr').length < 100", what="search")
    browser.find_element(By.ID, "clear").click()
    Select(browser.find_element(By.ID, "meta-key")).select_by_value("kind")
    Select(browser.find_element(By.ID, "meta-value")).select_by_value("mirrored")
    wait_for(browser, "[...document.querySelectorAll('#clips tbody tr')].length > 0 && "
                      "[...document.querySelectorAll('#clips tbody tr td:nth-child(2)')]"
                      ".every(td => td.textContent.includes('mirrored'))", what="metadata filter")
    mirrored = len(rows())
    status = browser.find_element(By.ID, "status").text
    assert status.startswith(f"{mirrored} of {GENERATED} clips"), status
    Select(browser.find_element(By.ID, "motif")).select_by_value("stillness")
    wait_for(browser, "[...document.querySelectorAll('#clips tbody tr')]"
                      ".every(r => r.textContent.includes('stillness'))", what="motif and metadata")
    assert len(rows()) <= mirrored
    assert opened == [], "the archive page read clip files"
    # a clip page: its pictures made on demand, from its own file only
    target = rows()[0].get_attribute("data-clip") if rows() else names[0]
    browser.get(f"{url}/clip/{target}")
    wait_for(browser, "document.body.dataset.ready === '1'", what="clip page")
    assert set(opened) == {target}
    no_console_errors(browser)
    print(f"\n{GENERATED} generated clips: first screen {first_screen * 1000:.0f} ms")
