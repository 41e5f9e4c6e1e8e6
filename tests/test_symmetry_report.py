"""The symmetry report in a real headless browser (Debian's Chromium): it renders
with no network, prints to a PDF of the expected pages, and a screenshot shows
the parts' bars."""
from __future__ import annotations

import re
import shutil
import subprocess
import tempfile

import numpy as np
import pytest
from PIL import Image

import bmsdb
from bmsdb.report import BAR_COLOUR, REPORT_PAGES, symmetry_html, write_report
from bmsdb.symmetry import clip_symmetry
from bmsdb.web.testing import CHROMIUM, CHROMIUM_FLAGS, chromium_missing, headless_chromium
from conftest import FIXTURES, ROOT

ARTIFACTS = ROOT / "test-artifacts"
missing = chromium_missing()
pytestmark = pytest.mark.skipif(missing is not None, reason=f"no headless browser: {missing}")


def pdf_pages(path) -> int:
    """Pages of a PDF: pdfinfo when installed, else its /Type /Page objects."""
    if shutil.which("pdfinfo"):
        out = subprocess.run(["pdfinfo", str(path)], capture_output=True, text=True, check=True)
        return int(re.search(r"^Pages:\s+(\d+)", out.stdout, re.M).group(1))
    return len(re.findall(rb"/Type\s*/Page(?!s)", path.read_bytes()))


def print_to_pdf(html_path, pdf_path) -> None:
    profile = tempfile.mkdtemp(prefix="bmsdb-chromium-")
    try:
        subprocess.run([CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                        "--no-pdf-header-footer", f"--print-to-pdf={pdf_path}",
                        html_path.as_uri()], capture_output=True, timeout=120, check=True)
    finally:
        shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    clip = bmsdb.read_clip(FIXTURES / "07_01.amc")
    path = tmp_path_factory.mktemp("report") / "07_01-symmetry.html"
    write_report(path, symmetry_html(clip, clip_symmetry(clip)))
    return path


def test_report_prints_to_the_expected_pages(report, tmp_path):
    pdf = tmp_path / "report.pdf"
    print_to_pdf(report, pdf)
    assert pdf.read_bytes().startswith(b"%PDF")
    assert pdf_pages(pdf) == REPORT_PAGES
    ARTIFACTS.mkdir(exist_ok=True)
    shutil.copy(pdf, ARTIFACTS / "symmetry-report.pdf")


def test_no_gait_report_is_one_page(tmp_path):
    clip = bmsdb.read_clip(FIXTURES / "05_11.amc")
    page, pdf = tmp_path / "dance.html", tmp_path / "dance.pdf"
    write_report(page, symmetry_html(clip, clip_symmetry(clip)))
    print_to_pdf(page, pdf)
    assert pdf_pages(pdf) == 1


def test_report_renders_offline_and_shows_the_bars(report):
    from selenium.webdriver.common.by import By
    with headless_chromium(1000, 1400) as driver:
        driver.get(report.as_uri())
        bars = driver.find_elements(By.CSS_SELECTOR, "rect.bar")
        assert len(bars) == 6                       # one per part
        assert driver.execute_script("return document.querySelector('img.spectrum').naturalWidth") > 400
        errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
        assert not errors, errors
        ARTIFACTS.mkdir(exist_ok=True)
        shot = ARTIFACTS / "symmetry-report.png"
        driver.save_screenshot(str(shot))
    pixels = np.asarray(Image.open(shot).convert("RGB")).reshape(-1, 3).astype(int)
    colour = np.array([int(BAR_COLOUR[k:k + 2], 16) for k in (1, 3, 5)])
    # the bars' colour covers at least the longest bar's area, 18 px high
    assert np.sum(np.all(np.abs(pixels - colour) <= 2, axis=1)) > 18 * 200


def test_clip_page_shows_the_stored_figures_of_a_walk_only(tmp_path):
    import time

    from selenium.webdriver.common.by import By

    from bmsdb.archive import Archive
    from bmsdb.web import open_app
    from bmsdb.web.testing import background_server
    store = tmp_path / "archive"
    with Archive.init(store) as archive:
        assert archive.ingest([FIXTURES / "07_01.amc", FIXTURES / "05_11.amc"]).ok
    with background_server(open_app(store)) as url, headless_chromium(1400, 1500) as driver:
        driver.get(url + "/clip/07_01")
        deadline = time.monotonic() + 30
        while driver.execute_script("return document.getElementById('symmetry-box').hidden"):
            assert time.monotonic() < deadline, "the symmetry panel never showed"
            time.sleep(0.05)
        rows = driver.find_elements(By.CSS_SELECTOR, "#symmetry-parts tr")
        assert [r.text.split()[0] for r in rows] == ["body", "legs", "hips", "knees", "arms",
                                                     "spine"]
        assert "strides of 1.08 s" in driver.find_element(By.ID, "symmetry-summary").text
        driver.get(url + "/clip/05_11")
        deadline = time.monotonic() + 30
        while not driver.execute_script("return !!page.info"):
            assert time.monotonic() < deadline, "the dance's page never loaded"
            time.sleep(0.05)
        assert driver.execute_script("return document.getElementById('symmetry-box').hidden")
