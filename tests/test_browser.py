"""report.html in a real browser: headless Chromium, driven by selenium.

The page must open offline, decode every image, draw the interactive 3-D
view (plotly: its SVG layers, its WebGL canvas, the time slider and the play
button), move it in time, log no console error, and look like something.
Skipped only where no Chromium is installed (``apt-get install chromium
chromium-driver``); under CI (``CI`` set) a missing browser is a failure.
"""

import base64
import io
import os
import shutil

import numpy as np
import pytest

webdriver = pytest.importorskip("selenium.webdriver")
PIL = pytest.importorskip("PIL.Image")

BROWSERS = ("chromium", "chromium-browser", "google-chrome")
DRIVERS = ("chromedriver",)
# tab:green and tab:red, the modules' colours in every figure and in the view
MODULE_RGB = [(0x2C, 0xA0, 0x2C), (0xD6, 0x27, 0x28)]


def _find(names):
    for name in names:
        path = shutil.which(name) or (f"/usr/lib/chromium/{name}" if os.path.exists(f"/usr/lib/chromium/{name}")
                                      else None)
        if path:
            return path
    return None


@pytest.fixture(scope="module")
def browser():
    binary, driver_path = _find(BROWSERS), _find(DRIVERS)
    if binary is None or driver_path is None:
        reason = "no Chromium and chromedriver here (apt-get install chromium chromium-driver)"
        if os.environ.get("CI"):
            pytest.fail(f"{reason}; CI must run the browser test")
        pytest.skip(reason)
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    opts = Options()
    opts.binary_location = binary
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1280,1000",
                "--hide-scrollbars", "--force-device-scale-factor=1",
                # WebGL without a GPU: Chromium's software renderer, which it
                # no longer falls back to by itself
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(options=opts, service=Service(executable_path=driver_path))
    driver.set_page_load_timeout(120)
    driver.set_script_timeout(60)
    yield driver
    driver.quit()


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    from octoskill.pipeline import run_demo

    out = tmp_path_factory.mktemp("browser") / "out"
    run_demo(out=out, runs=2, iterations=3, seed=0)
    return out / "report.html"


def _wait(driver, script, what, timeout=60):
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(driver, timeout, poll_frequency=0.2).until(lambda d: d.execute_script(script), what)


def _png(data: bytes):
    return PIL.open(io.BytesIO(data)).convert("RGB")


def _colour_pixels(image, rgb, tol=40) -> int:
    a = np.asarray(image, dtype=int)
    return int((np.abs(a - np.array(rgb)).max(axis=-1) <= tol).sum())


def test_report_in_chromium(browser, report, tmp_path):
    browser.get_log("browser")  # start from an empty console
    browser.get(report.as_uri())
    _wait(browser, "return document.readyState === 'complete'", "page loaded")
    _wait(browser, "return Array.from(document.images).every(i => i.complete)", "images loaded")
    _wait(browser, "var g = document.getElementById('view3d');"
                   "return !!(g && g._fullLayout && g.querySelector('.gl-container canvas'))",
          "plotly drew the 3-D scene")

    # every image decoded, with its size
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.alt, i.naturalWidth, i.naturalHeight])")
    from octoskill.report import FIGURES

    assert sorted(alt for alt, _, _ in images) == sorted(FIGURES)
    for alt, w, h in images:
        assert w > 0 and h > 0, (alt, w, h)

    # the 3-D view: SVG layers, a WebGL canvas of real size, the slider with one
    # step per frame, play and pause
    view = browser.execute_script("""
        var g = document.getElementById('view3d');
        var c = g.querySelector('.gl-container canvas');
        return {svg: g.querySelectorAll('svg.main-svg').length,
                canvas: [c.width, c.height],
                webgl: !!(c.getContext('webgl2') || c.getContext('webgl')),
                slider: g.querySelectorAll('.slider-container').length,
                steps: g.querySelectorAll('.slider-step-group .slider-step, .slider-labels .slider-label').length,
                buttons: Array.from(g.querySelectorAll('.updatemenu-button')).map(b => b.textContent),
                frames: g._transitionData._frames.length,
                traces: g._fullData.length,
                names: g._fullData.map(t => t.name)};
    """)
    assert view["svg"] >= 1
    assert view["canvas"][0] > 300 and view["canvas"][1] > 300
    assert view["webgl"]
    assert view["slider"] == 1
    assert view["frames"] >= 25
    assert {"play", "pause"} <= set(view["buttons"])
    names = " | ".join(view["names"])
    for part in ("octopus arm", "robot module 1, before refinement", "robot module 2, after refinement",
                 "robot tip trajectory, after refinement"):
        assert part in names

    # nothing fetched from anywhere: the page is one file
    remote = browser.execute_script(
        "return performance.getEntriesByType('resource').map(e => e.name)"
        ".filter(n => !n.startsWith('data:') && !n.startsWith('file:'))")
    assert remote == []

    # the slider's frames move the arm: go to the last one
    arm = "return document.getElementById('view3d').data.find(t => t.name === 'octopus arm').x.slice()"
    before = browser.execute_script(arm)
    browser.execute_async_script("""
        var done = arguments[0], g = document.getElementById('view3d');
        var last = g._transitionData._frames[g._transitionData._frames.length - 1].name;
        Plotly.animate(g, [last], {mode: 'immediate', frame: {duration: 0, redraw: true},
                                   transition: {duration: 0}}).then(() => done(true));
    """)
    after = browser.execute_script(arm)
    assert len(after) == len(before) and not np.allclose(after, before)

    # the view, as drawn: both module colours on the WebGL canvas (the legend,
    # which shows them too, hidden for this look)
    element = browser.find_element("id", "view3d")
    browser.execute_script("arguments[0].scrollIntoView()", element)
    shot = _png(element.screenshot_as_png)
    shot.save(tmp_path / "view3d.png")
    browser.execute_async_script("var done = arguments[0];"
                                 "Plotly.relayout('view3d', {showlegend: false}).then(() => done(true))")
    scene = _png(element.screenshot_as_png)
    for rgb in MODULE_RGB:
        assert _colour_pixels(scene, rgb) > 50, rgb

    # the whole page, not blank
    browser.execute_script("window.scrollTo(0, 0)")
    page = browser.execute_cdp_cmd("Page.captureScreenshot", {"captureBeyondViewport": True, "format": "png"})
    full = _png(base64.b64decode(page["data"]))
    full.save(tmp_path / "report.png")
    a = np.asarray(full)
    assert full.size[1] > 3000  # every section, not one screen
    assert a.std() > 20 and len(np.unique(a.reshape(-1, 3)[::97], axis=0)) > 200

    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert errors == []
