"""The report page in a real browser: headless Chromium (via chromedriver) renders it from file://.

Every image loads, the tables are in the rendered DOM, a screenshot is not blank, and at a phone's
width (390 px) and a laptop's (1,300 px) no element is wider than the viewport. Set
GW_TUNE_REPORT=DIR to check another report directory (a final study's, say) and
GW_TUNE_SCREENSHOT=FILE to keep the screenshot (the README's picture is made this way).
"""

from __future__ import annotations

import os
import shutil
import struct
import zlib
from pathlib import Path

import pytest

from tests.conftest import missing

# Checked before the session's study (`made`) is built: without a browser the test skips at once.
pytestmark = pytest.mark.usefixtures("chromium")


@pytest.fixture(scope="session")
def chromium() -> tuple[str, str]:
    """Paths of Chromium and chromedriver; skipped (failed under CI) when either is missing."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing("selenium", "pip install -e '.[test]'")
    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not (binary and driver):
        absent = ", ".join(n for n, p in (("chromium", binary), ("chromedriver", driver)) if not p)
        missing(f"Chromium and chromedriver on the PATH (not found: {absent})",
                "on Debian: apt-get install chromium chromium-driver")
    return binary, driver


@pytest.fixture
def browser(chromium, tmp_path):
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    binary, driver_path = chromium
    options = Options()
    options.binary_location = binary
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1366,900"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    yield driver
    driver.quit()


def page_images(browser) -> list[tuple[str, bool, int]]:
    """(src, loaded, natural width) of every image on the open page."""
    script = ("return [...document.images]"
              ".map(i => [i.getAttribute('src'), i.complete, i.naturalWidth])")
    return [tuple(image) for image in browser.execute_script(script)]


def png_pixels_vary(png: bytes) -> bool:
    """True when the screenshot has more than a handful of distinct byte values (not blank)."""
    width, height = struct.unpack(">II", png[16:24])
    data, pos = b"", 8
    while pos < len(png):
        length = struct.unpack(">I", png[pos:pos + 4])[0]
        kind = png[pos + 4:pos + 8]
        if kind == b"IDAT":
            data += png[pos + 8:pos + 8 + length]
        pos += 12 + length
    raw = zlib.decompress(data)
    return width > 500 and height > 500 and len(set(raw[::97])) > 20


WIDTHS = (390, 1300)
"""A phone's width and a laptop's, in CSS pixels."""

# Every element that reaches past the viewport's right or left edge, unless an ancestor clips it
# (a table inside its own scrolling box is fine: the box, not the page, scrolls).
_OVERFLOWING = """
const view = document.documentElement.clientWidth;
const clipped = el => {
  for (let p = el.parentElement; p && p !== document.body; p = p.parentElement) {
    if (['auto', 'scroll', 'hidden', 'clip'].includes(getComputedStyle(p).overflowX)) return true;
  }
  return false;
};
const bad = [...document.body.querySelectorAll('*')].filter(el => {
  const box = el.getBoundingClientRect();
  return box.width > 0 && (box.right > view + 0.5 || box.left < -0.5) && !clipped(el);
}).map(el => {
  const box = el.getBoundingClientRect();
  return `${el.tagName.toLowerCase()}${el.id ? '#' + el.id : ''}` +
         `${el.className ? '.' + el.className : ''}` +
         ` (${Math.round(box.left)}-${Math.round(box.right)} px)`;
});
return [view, document.documentElement.scrollWidth, bad];
"""


def overflow_at(browser, url: str, width: int) -> list[str]:
    """What is wider than the viewport when the page is opened in a window `width` px wide:
    the page itself if it scrolls sideways, and every element past an edge."""
    browser.set_window_size(width, 900)
    browser.get(url)
    view, scroll_width, elements = browser.execute_script(_OVERFLOWING)
    assert view <= width
    page = [f"the page: {scroll_width} px wide in a {view} px viewport"] if scroll_width > view \
        else []
    return page + elements


def test_the_overflow_check_finds_a_wide_element(browser, tmp_path):
    page = tmp_path / "wide.html"
    page.write_text('<!doctype html><meta name="viewport" content="width=device-width">'
                    '<div id="wide" style="width: 600px">x</div>'
                    '<div style="overflow-x: auto"><table id="ok" style="width: 900px">'
                    '<tr><td>y</td></tr></table></div>')
    found = overflow_at(browser, page.resolve().as_uri(), 390)
    assert found and found[0].startswith("the page")
    assert any(f.startswith("div#wide") for f in found)
    assert not any("table#ok" in f for f in found)


def test_report_renders_in_chromium(made, browser, tmp_path):
    report = Path(os.environ.get("GW_TUNE_REPORT", made.report))
    browser.get((report / "index.html").resolve().as_uri())
    images = page_images(browser)
    assert len(images) >= 5
    broken = [src for src, complete, width in images if not (complete and width > 0)]
    assert not broken, f"images that did not load: {broken}"
    tables = browser.execute_script("return [...document.querySelectorAll('table')].map(t => t.id)")
    for table_id in ("t-summary", "t-pareto", "t-env-chosen", "t-validation-differences",
                     "t-ablation_summary", "t-trials"):
        assert table_id in tables
    rows = browser.execute_script("return document.querySelectorAll('#t-trials tbody tr').length")
    assert rows == len(made.study().trials) or "GW_TUNE_REPORT" in os.environ
    width = browser.execute_script("return document.documentElement.scrollWidth")
    assert width <= 1366, "the page scrolls sideways at laptop width"
    shot = browser.get_screenshot_as_png()
    assert png_pixels_vary(shot)
    keep = os.environ.get("GW_TUNE_SCREENSHOT")
    if keep:
        browser.set_window_size(1366, 2400)
        Path(keep).write_bytes(browser.get_screenshot_as_png())


def test_ablation_page_renders_in_chromium(browser, cli, tmp_path):
    out = tmp_path / "ablation"
    code, _, _ = cli("ablate", "--params", "paper-final", "--envs", "ES20M5,ES20M20",
                     "--iterations", 60, "--draws", 3, "--out", out, "-q")
    assert code == 0
    browser.get((out / "index.html").resolve().as_uri())
    images = page_images(browser)
    assert [(src, complete, width > 0) for src, complete, width in images] == [
        ("differences.png", True, True)]
    tables = browser.execute_script("return [...document.querySelectorAll('table')].map(t => t.id)")
    assert {"t-summary", "t-differences", "t-variants", "t-env-MH", "t-env-MWG", "t-env-deaths",
            "t-setup"} <= set(tables)
    rows = browser.execute_script("return document.querySelectorAll('#t-summary tbody tr').length")
    assert rows == 9  # the full model and the eight variants
    assert browser.execute_script("return document.documentElement.scrollWidth") <= 1366
    assert png_pixels_vary(browser.get_screenshot_as_png())


@pytest.mark.parametrize("width", WIDTHS)
def test_report_fits_the_screen(made, browser, width):
    """At a phone's width and a laptop's nothing is wider than the viewport: tables scroll inside
    their own box, side-by-side tables stack, images shrink."""
    report = Path(os.environ.get("GW_TUNE_REPORT", made.report))
    found = overflow_at(browser, (report / "index.html").resolve().as_uri(), width)
    assert not found, f"wider than the {width} px window: " + "; ".join(found[:20])


@pytest.mark.parametrize("width", WIDTHS)
def test_ablation_page_fits_the_screen(browser, cli, tmp_path, width):
    out = tmp_path / "ablation"
    code, _, _ = cli("ablate", "--params", "paper-final", "--envs", "ES20M5,ES20M20",
                     "--iterations", 30, "--draws", 2, "--out", out, "-q")
    assert code == 0
    found = overflow_at(browser, (out / "index.html").resolve().as_uri(), width)
    assert not found, f"wider than the {width} px window: " + "; ".join(found[:20])
