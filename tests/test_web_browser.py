"""The calculator page in real headless Chromium (Debian's /usr/bin/chromium via playwright).

One `flowdir serve` process and one browser serve the whole module; each test gets a
fresh page. Screenshots land in the test's tmp_path.
"""

from __future__ import annotations

import json
import math
import os
import re
import time

import _browser
import pytest
from _browser import CHROMIUM

VIEWPORT = {"width": 1280, "height": 1000}

if not os.path.exists(CHROMIUM):
    pytest.skip(
        f"{CHROMIUM} is absent: `make chromium` (part of `make test`) installs it",
        allow_module_level=True,
    )

sync_api = pytest.importorskip("playwright.sync_api")
expect = sync_api.expect


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """`flowdir serve` on a free loopback port (port 0; the port is read from its log)."""
    yield from _browser.serve(tmp_path_factory, start_s=60)


@pytest.fixture(scope="module")
def browser():
    yield from _browser.launch()


@pytest.fixture(scope="module")
def shared_page(browser, server):
    """One page for the module: loading plotly.min.js costs seconds on a busy 2-core box."""
    context = browser.new_context(viewport=VIEWPORT)
    context.grant_permissions(["clipboard-read", "clipboard-write"], origin=server)
    pg = context.new_page()
    pg.set_default_timeout(5000)
    pg.problems = []  # console errors, page errors, requests that leave the server
    pg.motion_posts = []
    pg.on("console", lambda m: m.type == "error" and pg.problems.append(f"console: {m.text}"))
    pg.on("pageerror", lambda e: pg.problems.append(f"page error: {e}"))

    def on_request(req):
        if not req.url.startswith(server):
            pg.problems.append(f"request outside the server: {req.url}")
        if req.url.endswith("/api/v1/motion"):
            pg.motion_posts.append(req.post_data)

    pg.on("request", on_request)
    pg.goto(server + "/", wait_until="load", timeout=60_000)
    assert pg.evaluate("typeof window.Plotly") == "object"
    yield pg
    context.close()


@pytest.fixture
def page(shared_page):
    """The shared page, back to its defaults with Reset (which a test below checks)."""
    pg = shared_page
    pg.set_viewport_size(VIEWPORT)
    pg.click("#reset")
    pg.wait_for_timeout(250)  # let a debounced update of the last test run and be dropped
    pg.click("#reset")
    pg.problems.clear()
    pg.motion_posts.clear()
    return pg


def text(page, sel):
    return page.locator(sel).inner_text().strip()


def number(page, sel):
    """The first number shown in an element (typographic minus read as '-')."""
    m = re.search(r"[−-]?\d+(?:\.\d+)?", text(page, sel))
    assert m, f"{sel} shows no number: {text(page, sel)!r}"
    return float(m.group(0).replace("−", "-"))


def fill(page, **values):
    ids = {"y_axis": "y-axis"}
    for key, value in values.items():
        sel = "#" + ids.get(key, key)
        if page.locator(sel).evaluate("e => e.tagName") == "SELECT":
            page.select_option(sel, value)
        else:
            page.fill(sel, value)


def calculate(page, expect_direction=None):
    page.click("#calculate")
    if expect_direction:
        shows(page, "#direction", expect_direction)


def shows(page, sel, start):
    """Wait until ``sel``'s text starts with ``start`` (the page's CSP forbids eval-based waits)."""
    expect(page.locator(sel)).to_have_text(re.compile("^" + re.escape(start)))


def visible_errors(page):
    return [e.inner_text() for e in page.locator(".error").all() if e.is_visible()]


def vector_end(page):
    """Where the dial draws the motion vector's tip (SVG: x right, y down)."""
    line = page.locator("#dial line.dial-vector")
    return float(line.get_attribute("x2")), float(line.get_attribute("y2"))


def zero_end(page):
    line = page.locator("#dial line.dial-zero")
    return float(line.get_attribute("x2")), float(line.get_attribute("y2"))


# --- the worked examples ------------------------------------------------------------------


def test_car_example(page, tmp_path):
    fill(page, dx="15", dy="-8", dt="0.04")
    calculate(page, "28.07°")
    assert number(page, "#vx") == 375
    assert number(page, "#vy") == -200
    assert number(page, "#speed") == 425
    assert text(page, "#direction-words").startswith("up and to the right")
    assert "ENE" in text(page, "#direction-words")
    # the dial: the vector points up and to the right on screen, at atan(8/15)
    x, y = vector_end(page)
    assert x > 0 and y < 0 and math.atan2(-y, x) == pytest.approx(math.atan2(8, 15), abs=1e-3)
    zx, zy = zero_end(page)  # Horizontal (Right is 0°): 0° points right
    assert zx > 0 and zy == 0
    # plotly drew the chart
    assert page.locator("#chart svg.main-svg").count() >= 1
    assert page.locator("#chart .bars .point").count() == 3
    assert "atan2(−Δy, Δx) = atan2(8, 15) = 28.07°" in text(page, "#formulas")
    page.screenshot(path=tmp_path / "car.png", full_page=True)
    assert page.problems == []


def test_drone_example(page, tmp_path):
    fill(page, dx="-10", dy="15", fps="30", reference="down-cw")
    calculate(page, "33.69°")
    assert number(page, "#vx") == -300
    assert number(page, "#vy") == 450
    assert number(page, "#speed") == pytest.approx(540.833, abs=1e-3)
    assert text(page, "#direction-words").startswith("down and to the left")
    assert "1/30 s = 0.0333333 s" in text(page, "#dt-hint")
    x, y = vector_end(page)  # down and to the left on screen
    assert x < 0 and y > 0 and math.atan2(-x, y) == pytest.approx(math.atan2(10, 15), abs=1e-3)
    zx, zy = zero_end(page)  # Vertical (Down is 0°): 0° points down
    assert zx == 0 and zy > 0
    page.locator(".results").screenshot(path=tmp_path / "drone.png")
    assert page.problems == []


def test_the_seed_pages_minus_28_is_the_y_up_reading(page):
    fill(page, dx="15", dy="-8", dt="0.04", y_axis="up")
    calculate(page, "−28.07°")
    assert text(page, "#direction-words").startswith("down and to the right")
    x, y = vector_end(page)
    assert x > 0 and y > 0  # with y up, dy = -8 is down on screen


def test_uncertainty_shows_plus_minus(page):
    fill(page, dx="15", dy="-8", dt="0.04", sigma="0.5")
    calculate(page, "28.07°")
    assert "± 1.69°" in text(page, "#direction")  # 0.5 / 17 rad
    assert "± 12.5" in text(page, "#speed")  # 0.5 px / 0.04 s
    assert "± 12.5" in text(page, "#vx")


def test_zero_motion(page):
    fill(page, dx="0", dy="0", dt="1")
    calculate(page, "undefined")
    assert text(page, "#direction") == "undefined — no motion"
    assert page.locator("#dial line.dial-vector").count() == 0


# --- buttons ------------------------------------------------------------------------------


def test_reset(page):
    fill(page, dx="15", dy="-8", dt="0.04", reference="up-cw", sigma="0.2")
    calculate(page, "61.93°")
    page.click("#reset")
    for sel in ("#dx", "#dy", "#dt", "#fps", "#sigma"):
        assert page.input_value(sel) == ""
    assert page.input_value("#reference") == "right-ccw"
    assert page.input_value("#y-axis") == "down"
    assert text(page, "#direction") == "—"
    assert text(page, "#vx") == "—" and text(page, "#speed") == "—"
    assert page.locator("#chart svg.main-svg").count() == 0
    assert visible_errors(page) == []


def test_copy_results(page):
    fill(page, dx="15", dy="-8", dt="0.04")
    calculate(page, "28.07°")
    page.click("#copy")
    expect(page.locator("#copy-status")).to_contain_text("copied")
    clip = page.evaluate("navigator.clipboard.readText()")
    assert "Direction: 28.07°" in clip and "up and to the right" in clip
    assert "Vx: 375 px/s" in clip and "Vy: -200 px/s" in clip and "Speed: 425 px/s" in clip
    assert "Horizontal (Right is 0°)" in clip and "y-axis down" in clip


def test_copy_before_calculating_says_so(page):
    page.click("#copy")
    assert "calculate first" in text(page, "#copy-status")


def test_examples_buttons(page):
    page.click("#example-drone")
    shows(page, "#direction", "33.69°")
    assert page.input_value("#fps") == "30" and page.input_value("#reference") == "down-cw"


# --- validation -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("dt", "0", "greater than 0"),
        ("dt", "-0.04", "negative"),
        ("dt", "", "Enter Δt"),
        ("dt", "soon", "not a number"),
        ("dx", "", "Enter Δx"),
        ("dx", "abc", "not a number"),
        ("dy", "1..2", "not a number"),
        ("fps", "0", "greater than 0"),
        ("sigma", "-1", "negative"),
    ],
)
def test_validation_messages(page, tmp_path, field, value, words):
    values = {"dx": "15", "dy": "-8", "dt": "0.04", field: value}
    if field == "fps":
        values["dt"] = ""
    fill(page, **values)
    page.wait_for_timeout(300)  # the live update of the last keystroke
    posts = len(page.motion_posts)
    page.click("#calculate")
    box = page.locator(f"#{field}-error")
    box.wait_for(state="visible")
    assert words in box.inner_text()
    assert "error" in box.get_attribute("class")
    assert page.get_attribute(f"#{field}", "aria-invalid") == "true"
    assert text(page, "#direction") == "—" and text(page, "#vx") == "—"
    assert len(page.motion_posts) == posts  # nothing the server would reject was sent
    for body in map(json.loads, page.motion_posts):  # what was sent while typing was valid
        assert body.get("dt", 1) > 0 and body.get("fps", 1) > 0 and body.get("sigma_px", 0) >= 0
    if field == "dt" and value == "0":
        page.screenshot(path=tmp_path / "validation.png")
    assert page.problems == []


def test_server_refusal_is_shown_next_to_the_field(page):
    """Numbers the page accepts but the calculator refuses: its message goes under the field."""
    fill(page, dx="1.7e308", dy="1.7e308", dt="1")  # |d| overflows a double
    page.click("#calculate")
    box = page.locator("#dx-error")
    box.wait_for(state="visible")
    assert "too large" in box.inner_text()
    assert text(page, "#direction") == "—"
    assert len(page.motion_posts) == 1
    # Chromium logs every 4xx fetch to the console; that one is expected here.
    assert [p for p in page.problems if "status of 422" not in p] == []


def test_results_update_as_you_type(page):
    page.fill("#dx", "15")
    page.fill("#dy", "-")  # a number on its way: no error yet, no result
    page.wait_for_timeout(400)
    assert visible_errors(page) == [] and text(page, "#direction") == "—"
    page.fill("#dy", "-8")
    page.fill("#dt", "0.04")  # no click
    shows(page, "#direction", "28.07°")
    page.fill("#dy", "8")
    shows(page, "#direction", "−28.07°")
    assert number(page, "#vy") == 200
    page.select_option("#reference", "up-cw")
    shows(page, "#direction", "118.07°")
    page.fill("#fps", "25")  # typing a frame rate replaces Δt
    shows(page, "#vx", "375")
    assert page.input_value("#dt") == ""
    assert visible_errors(page) == []


def test_narrow_screen(page, tmp_path):
    page.set_viewport_size({"width": 390, "height": 844})
    fill(page, dx="-10", dy="15", fps="30", reference="down-cw")
    calculate(page, "33.69°")
    width = page.evaluate("document.documentElement.scrollWidth")
    assert width <= 390, f"the page scrolls sideways ({width}px)"
    page.screenshot(path=tmp_path / "narrow.png", full_page=True)


def test_calculator_links_to_the_analysis_page(page):
    link = page.locator("nav a[href='/analyze']")
    assert link.inner_text() == "Analyse"


# --- the analysis page ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def analyze(browser, server):
    context = browser.new_context(viewport=VIEWPORT, accept_downloads=True)
    pg = context.new_page()
    pg.set_default_timeout(20_000)
    pg.problems = []
    pg.on("console", lambda m: m.type == "error" and pg.problems.append(f"console: {m.text}"))
    pg.on("pageerror", lambda e: pg.problems.append(f"page error: {e}"))
    pg.on(
        "request",
        lambda r: (
            r.url.startswith((server, "blob:", "data:"))
            or pg.problems.append(f"request outside the server: {r.url}")
        ),
    )
    pg.goto(server + "/analyze", wait_until="load", timeout=60_000)
    yield pg
    context.close()


def progress_until_done(page, timeout=60.0):
    """The job's progress values seen while waiting for the results."""
    seen, deadline = [], time.monotonic() + timeout
    while not page.locator("#results-body").is_visible():
        assert time.monotonic() < deadline, f"no results; job says {text(page, '#job-text')!r}"
        value = page.get_attribute("#job-progress", "value")
        if value is not None:
            seen.append(float(value))
        page.wait_for_timeout(30)
    return seen


def drag(page, sel, a, b):
    """Drag across ``sel`` from fraction ``a`` to fraction ``b`` of its box."""
    box = page.locator(sel).bounding_box()
    page.mouse.move(box["x"] + a[0] * box["width"], box["y"] + a[1] * box["height"])
    page.mouse.down()
    page.mouse.move(box["x"] + b[0] * box["width"], box["y"] + b[1] * box["height"], steps=4)
    page.mouse.up()


def test_analyse_the_sample_clip(analyze, server, tmp_path):
    import csv
    import io

    from flowdir.web.api_uploads import sample_truth

    page = analyze
    truth = sample_truth()
    vx, vy = truth["velocity_px_per_frame"]
    direction = math.degrees(math.atan2(-vy, vx))  # y down: -vy is up on screen
    page.check("#source-sample")
    page.locator("#roi-wrap").wait_for(state="visible")  # the sample's first frame
    assert "320 × 240 px" in text(page, "#source-info")
    expect(page.locator("#expect-dir")).to_have_value("26.57")  # prefilled: the sample's truth
    page.select_option("#reference", "up-cw")  # as a compass bearing: atan2(2, 1) from up
    expect(page.locator("#expect-dir")).to_have_value(f"{90 - direction:.2f}")
    page.select_option("#reference", "right-ccw")
    expect(page.locator("#expect-dir")).to_have_value(f"{direction:.2f}")
    page.select_option("#method", "fast")
    page.click("#start-button")
    seen = progress_until_done(page)
    assert any(0 < v < 1 for v in seen), seen  # the bar moved before the end
    shows(page, "#job-text", "Done")
    assert page.get_attribute("#job-progress", "value") == "1"
    assert number(page, "#result-direction") == pytest.approx(direction, abs=3)
    assert text(page, "#result-extra") == "1"  # one alert: the way back
    assert "1 alert" in text(page, "#result-expected")
    # the timeline: one point per pair, the alert as a shaded band
    points = page.locator("#timeline .scatterlayer .trace").first.locator(".point")
    assert points.count() == truth["frames"] - 1
    assert page.locator("#timeline .shapelayer path").count() >= 1
    rows = page.locator("#alerts-table tbody tr")
    assert rows.count() == 1 and rows.first.locator("td").first.inner_text() == "2.80 s"
    for pic in ("#pic-color", "#pic-arrows", "#pic-rose"):  # drawn on first request
        expect(page.locator(pic)).to_have_js_property("complete", True, timeout=20_000)
        assert page.locator(pic).evaluate("img => img.naturalWidth > 0"), pic
    # downloads: each link answers; the CSV one downloads the rows
    links = {a.get_attribute("data-kind"): a.get_attribute("href")
             for a in page.locator("#download-list a").all()}  # fmt: skip
    assert set(links) == {"csv", "json", "video", "timeline", "objects"}  # objects: on by default
    types = {"json": "application/json", "video": "video/mp4", "timeline": "image/png"}
    for kind, href in links.items():
        r = page.request.get(server + href)
        assert r.status == 200, kind
        assert r.headers["content-type"].startswith(types.get(kind, "text/csv")), kind
    with page.expect_download() as d:
        page.click("#download-list a[data-kind=csv]")
    table = list(csv.DictReader(io.StringIO(open(d.value.path()).read())))
    assert len([r for r in table if r["scope"] == "frame"]) == truth["frames"] - 1
    assert d.value.suggested_filename == "sample-flowdir.csv"
    page.screenshot(path=tmp_path / "analyze-sample.png", full_page=True)
    page.locator("#results").screenshot(path=tmp_path / "analyze-sample-results.png")
    assert page.problems == []


def test_analyse_two_images_with_a_region(analyze, tmp_path):
    import cv2
    import numpy as np

    from flowdir.evaluate import fourier_shift, texture

    page = analyze
    a = texture((240, 320), seed=5)
    b = a.copy()
    b[:, :160] = fourier_shift(a, 2.0, -1.0)[:, :160]  # only the left half moves
    for name, img in (("a.png", a), ("b.png", b)):
        cv2.imwrite(str(tmp_path / name), np.clip(np.round(img), 0, 255).astype(np.uint8))
    page.check("#source-images")
    page.set_input_files("#image0", tmp_path / "a.png")
    page.set_input_files("#image1", tmp_path / "b.png")
    page.locator("#roi-wrap").wait_for(state="visible")
    assert "320 × 240 px" in text(page, "#source-info")
    page.fill("#expect-dir", "")
    page.fill("#expect-tol", "")
    # a region drawn on the picture is given in pixels of the image
    drag(page, "#roi-canvas", (0.05, 0.1), (0.45, 0.9))
    x, y, w, h = (int(v) for v in page.input_value("#roi").split(","))
    assert (x, y, w, h) == pytest.approx((16, 24, 128, 192), abs=1)
    page.fill("#pair-fps", "25")
    page.select_option("#method", "balanced")
    page.click("#start-button")
    page.locator("#results-body").wait_for(state="visible")
    assert number(page, "#result-direction") == pytest.approx(math.degrees(math.atan2(1, 2)), abs=1)
    assert number(page, "#result-speed") == pytest.approx(25 * math.hypot(2, 1), rel=0.03)
    assert f"inside the region {x},{y},{w},{h}" in text(page, "#result-note")
    for pic in ("#pic-color", "#pic-arrows", "#pic-rose"):
        assert page.locator(pic).evaluate("img => img.complete && img.naturalWidth > 0"), pic
    assert page.locator("#download-list a[data-kind=json]").count() == 1
    page.screenshot(path=tmp_path / "analyze-pair-moving.png", full_page=True)
    # the right half stands still: a region there finds (next to) no motion
    page.fill("#roi", "180,20,120,200")
    page.click("#start-button")
    shows(page, "#result-note", "320 × 240 px, inside the region 180,20,120,200")
    assert number(page, "#result-speed") < 0.2 * 25 * math.hypot(2, 1)
    page.locator("#results").screenshot(path=tmp_path / "analyze-pair.png")
    assert page.problems == []


def test_a_file_that_is_no_video_is_refused_next_to_its_input(analyze):
    page = analyze
    page.check("#source-video")
    junk = {"name": "junk.mp4", "mimeType": "video/mp4", "buffer": b"nope" * 500}
    page.set_input_files("#video-file", files=[junk])
    box = page.locator("#video-file-error")
    box.wait_for(state="visible")
    assert "junk.mp4" in box.inner_text() and "not a video" in box.inner_text()
    page.click("#start-button")
    assert "Choose a video file" in box.inner_text()  # nothing usable was uploaded
    # Chromium logs the 422 answer to the console; that one is expected here.
    assert [p for p in page.problems if "status of 422" not in p] == []
    page.problems.clear()


def test_api_docs_work_offline(browser, server):
    context = browser.new_context(viewport=VIEWPORT)
    pg = context.new_page()
    outside = []
    pg.on("request", lambda r: r.url.startswith(server) or outside.append(r.url))
    pg.goto(server + "/docs", wait_until="load", timeout=60_000)
    expect(pg.locator(".swagger-ui .title")).to_contain_text("flowdir", timeout=20_000)
    expect(pg.locator(".opblock-summary-path").first).to_be_visible()
    assert pg.locator(".opblock-summary-path", has_text="/api/v1/flow").count() == 1
    context.close()
    assert outside == []


def test_analysis_page_on_a_narrow_screen(analyze, tmp_path):
    page = analyze
    page.set_viewport_size({"width": 390, "height": 844})
    try:
        page.check("#source-sample")
        page.locator("#roi-wrap").wait_for(state="visible")
        width = page.evaluate("document.documentElement.scrollWidth")
        assert width <= 390, f"the page scrolls sideways ({width}px)"
        page.screenshot(path=tmp_path / "analyze-narrow.png")
    finally:
        page.set_viewport_size(VIEWPORT)
