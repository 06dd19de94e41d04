"""The calculator and analysis pages as a user sees them, in headless Chromium.

Help content (folded topics), nothing loaded from the internet, a phone-sized screen
(results brought into view, no sideways scrolling, the alerts table), stale results
after an unreadable upload, and the results panel's message for an invalid Δt.
Same setup as tests/test_web_browser.py: one `flowdir serve` and one browser per module.
"""

from __future__ import annotations

import os
import re
import time

import _browser
import pytest
from _browser import CHROMIUM

PHONE = {"width": 390, "height": 844}
DESKTOP = {"width": 1280, "height": 1000}

if not os.path.exists(CHROMIUM):
    pytest.skip(f"{CHROMIUM} is absent: `make chromium` installs it", allow_module_level=True)

sync_api = pytest.importorskip("playwright.sync_api")
expect = sync_api.expect


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """`flowdir serve` on a free loopback port (the port is read from its log)."""
    yield from _browser.serve(tmp_path_factory, start_s=180)


@pytest.fixture(scope="module")
def browser():
    yield from _browser.launch()


def open_page(browser, server, path, viewport):
    """A new page on ``path``; ``pg.requests`` records every URL the page asks for."""
    context = browser.new_context(viewport=viewport)
    pg = context.new_page()
    pg.set_default_timeout(20_000)
    pg.requests = []
    pg.errors = []
    pg.on("request", lambda r: pg.requests.append(r.url))
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    pg.goto(server + path, wait_until="load", timeout=60_000)
    return pg


@pytest.fixture(scope="module")
def calc(browser, server):
    pg = open_page(browser, server, "/", PHONE)
    assert pg.evaluate("typeof window.Plotly") == "object"
    yield pg
    pg.context.close()


@pytest.fixture
def phone(calc):
    calc.set_viewport_size(PHONE)
    calc.click("#reset")
    calc.evaluate("window.scrollTo(0, 0)")
    return calc


def text(page, sel):
    return page.locator(sel).inner_text().strip()


def no_sideways_scroll(page):
    width, inner = page.evaluate("[document.documentElement.scrollWidth, window.innerWidth]")
    assert width <= inner, f"the page scrolls sideways: {width} px wide in a {inner} px window"


# --- the help -----------------------------------------------------------------------------

# topic id → (words of its heading, what it must cover)
TOPICS = {
    "help-who": ("who", ["engineers", "surveillance", "robot", "3-D"]),
    "help-how": (
        "step by step",
        ["Δx = x₂ − x₁", "frame rate", "reference axis", "Calculate", "Copy Results"],
    ),
    "help-variables": ("variables", ["Δx", "Δy", "Δt", "px/s", "σ"]),
    "help-ranges": ("typical ranges", ["Δx, Δy (px)", "fps", "Reference axis", "0.0333", "σ (px)"]),
    "help-angle": ("angle", ["Right is 0°", "Down is 0°", "Compass", "cartToPolar"]),
    "help-examples": (
        "worked examples",
        ["+28.07°", "425 px/s", "+33.69°", "540.83 px/s", "down and to the left"],
    ),
    "help-misconceptions": (
        "misconceptions",
        [
            "negative Δy",
            "atan2(Δy, Δx)",
            "clockwise on screen",
            "no direction",
            "depends on Δt",
            "px/s is m/s",
            "apparent",
            "3-D motion",
        ],
    ),
    "help-decisions": (
        "acting on",
        [
            "Navigation",
            "Surveillance",
            "Robotics",
            "noise floor",
            "threshold",
            "tolerance",
            "± 1.69°",
            "dead band",
            "uncertainty",
        ],
    ),
    "help-accuracy": (
        "accuracy",
        [
            "Illumination",
            "Deformation",
            "Occlusion",
            "Texture-less",
            "Motion blur",
            "Large displacements",
            "Compression noise",
            "algorithm",
            "Frame rate",
            "DIS fast",
            "DIS medium",
            "DeepFlow",
            "Farnebäck",
            "TV-L1",
            "fast (preset)",
            "balanced (preset)",
            "accurate (preset)",
        ],
    ),
    "help-faq": (
        "faq",
        ["frame differencing", "3-D motion", "real time", "motion blur", "static scene"],
    ),
}
FAQ = ["faq-differencing", "faq-3d", "faq-realtime", "faq-blur", "faq-static"]


def test_help_topics_are_there_and_fold(phone):
    page = phone
    page.set_viewport_size(DESKTOP)
    for topic, (heading, phrases) in TOPICS.items():
        box = page.locator(f"#help details#{topic}")
        assert box.count() == 1, f"no help topic #{topic}"
        title = box.locator("> summary h3")
        assert heading in title.inner_text().lower(), (topic, title.inner_text())
        body = box.evaluate("d => d.textContent")
        missing = [p for p in phrases if p.lower() not in body.lower()]
        assert not missing, f"#{topic} does not cover {missing}"
        # folded: a click on the heading opens and closes it
        was_open = box.evaluate("d => d.open")
        assert was_open == (topic == "help-how"), f"#{topic} open={was_open}"
        title.click()
        assert box.evaluate("d => d.open") != was_open
        title.click()
        assert box.evaluate("d => d.open") == was_open
    for entry in FAQ:
        assert page.locator(f"#help-faq dt#{entry}").count() == 1, entry
    assert page.locator("#help-accuracy table tbody tr").count() >= 8
    assert page.errors == []


def test_a_link_to_a_folded_topic_opens_it(phone):
    page = phone
    assert not page.locator("#help-faq").evaluate("d => d.open")
    page.evaluate("location.hash = 'faq-blur'")
    expect(page.locator("#faq-blur")).to_be_visible()
    assert page.locator("#help-faq").evaluate("d => d.open")
    expect(page.locator("#faq-blur")).to_be_in_viewport()
    page.locator("#help-faq > summary h3").click()  # fold it again for the other tests
    page.evaluate("history.replaceState(null, '', '/')")


@pytest.mark.parametrize("path", ["/", "/analyze"])
def test_nothing_is_loaded_from_outside_the_server(browser, server, path):
    page = open_page(browser, server, path, DESKTOP)
    try:
        for box in page.locator("details").all():
            box.evaluate("d => d.open = true")
        if path == "/":
            page.click("#example-car")
            expect(page.locator("#direction")).to_have_text(re.compile("^28.07°"))
        else:
            page.locator("#roi-wrap").wait_for(state="visible")  # the sample's first frame
        page.wait_for_timeout(300)
        assert any(u.endswith("/static/vendor/plotly.min.js") for u in page.requests)
        assert server.startswith("http://127.0.0.1:")
        outside = [u for u in page.requests if not u.startswith((server, "blob:", "data:"))]
        assert outside == []
        # and nothing in the markup points elsewhere
        links = page.evaluate(
            "[...document.querySelectorAll('[src],link[href]')].map(e => e.src || e.href)"
        )
        assert links and all(u.startswith(server) for u in links), links
        assert page.errors == []
    finally:
        page.context.close()


# --- the calculator on a phone ------------------------------------------------------------


def tap_calculate_at_the_bottom_of_the_screen(page):
    """As a user does: the Calculate button just in view at the bottom, then a tap."""
    page.locator("#calculate").evaluate(
        "b => window.scrollBy(0, b.getBoundingClientRect().bottom - window.innerHeight + 12)"
    )
    box = page.locator("#calculate").bounding_box()
    height = page.viewport_size["height"]
    assert box["y"] + box["height"] <= height and box["y"] > height / 2
    page.click("#calculate")


def test_phone_results_come_into_view_after_calculate(phone, tmp_path):
    page = phone
    page.fill("#dx", "15")
    page.fill("#dy", "-8")
    page.fill("#dt", "0.04")
    page.wait_for_timeout(400)  # the live update
    tap_calculate_at_the_bottom_of_the_screen(page)
    expect(page.locator("#direction")).to_have_text(re.compile("^28.07°"))
    for sel in ("#direction", "#direction-words", "#speed"):
        expect(page.locator(sel)).to_be_in_viewport(ratio=1, timeout=5000)
    page.wait_for_timeout(600)  # a smooth scroll has ended
    top = page.locator("#results").bounding_box()["y"]
    assert 0 <= top <= 60, top  # the results start at the top of the screen
    no_sideways_scroll(page)
    page.screenshot(path=tmp_path / "phone-calculated.png")
    page.screenshot(path=tmp_path / "phone-full.png", full_page=True)
    # with every help topic open the page still fits the screen
    for box in page.locator("#help details").all():
        box.evaluate("d => d.open = true")
    no_sideways_scroll(page)
    page.screenshot(path=tmp_path / "phone-help.png", full_page=True)
    for box in page.locator("#help details").all():
        box.evaluate("d => d.open = d.id === 'help-how'")


def test_an_example_on_a_phone_shows_its_result(phone):
    phone.click("#example-drone")
    expect(phone.locator("#direction")).to_have_text(re.compile("^33.69°"))
    expect(phone.locator("#direction")).to_be_in_viewport(ratio=1, timeout=5000)


def test_a_wide_screen_does_not_jump(phone):
    """Form and results side by side: the page stays where the user put it."""
    page = phone
    page.set_viewport_size({"width": 1280, "height": 600})
    page.fill("#dx", "15")
    page.fill("#dy", "-8")
    page.fill("#dt", "0.04")
    page.wait_for_timeout(400)  # the live update
    tap_calculate_at_the_bottom_of_the_screen(page)
    before = page.evaluate("window.scrollY")
    assert before > 0 and page.locator("#results").bounding_box()["y"] < 0
    expect(page.locator("#direction")).to_have_text(re.compile("^28.07°"))
    page.wait_for_timeout(600)
    assert page.evaluate("window.scrollY") == before
    expect(page.locator("#calculate")).to_be_in_viewport(ratio=1)
    no_sideways_scroll(page)


# --- what the results panel says without a result ----------------------------------------


def test_dt_zero_is_named_in_the_results_panel(phone, tmp_path):
    page = phone
    page.fill("#dx", "15")
    page.fill("#dy", "-8")
    page.fill("#dt", "0")
    tap_calculate_at_the_bottom_of_the_screen(page)
    page.locator("#dt-error").wait_for(state="visible")
    # the field's message shows on blur, the panel's when Calculate's update has run
    expect(page.locator("#direction-words")).to_contain_text("Δt must be greater than 0 s")
    words = text(page, "#direction-words")
    assert words == text(page, "#dt-error")  # the same words as next to the field
    assert "Enter Δx" not in words and text(page, "#direction") == "—"
    assert "problem" in page.get_attribute("#direction-words", "class")
    page.locator("#form").screenshot(path=tmp_path / "dt-zero-form.png")
    # a negative Δt, then a missing one (while typing): each says what is wrong
    page.fill("#dt", "-1")
    expect(page.locator("#direction-words")).to_contain_text("Δt cannot be negative")
    page.fill("#dt", "")
    page.click("#reset")
    page.fill("#dx", "15")
    page.fill("#dy", "-8")
    expect(page.locator("#direction-words")).to_have_text(
        "Enter Δt (or the frame rate) to see the result."
    )
    page.fill("#dt", "0.04")
    expect(page.locator("#direction")).to_have_text(re.compile("^28.07°"))
    assert "problem" not in (page.get_attribute("#direction-words", "class") or "")
    page.click("#reset")
    assert text(page, "#direction-words") == "Enter Δx, Δy and Δt — or try an example."


# --- the analysis page on a phone --------------------------------------------------------


@pytest.fixture(scope="module")
def analyze(browser, server):
    pg = open_page(browser, server, "/analyze", PHONE)
    pg.set_default_timeout(30_000)
    yield pg
    pg.context.close()


def analyse_the_sample(page):
    """The sample clip with its true direction expected: the way back is one alert."""
    page.check("#source-sample")
    page.locator("#roi-wrap").wait_for(state="visible")
    expect(page.locator("#expect-dir")).to_have_value("26.57")
    page.select_option("#method", "fast")
    page.locator("#annotate").evaluate("e => { e.checked = false; }")  # saves time; not needed
    page.click("#start-button")
    deadline = time.monotonic() + 120
    while not page.locator("#results-body").is_visible():
        problem = [t for t in (text(page, "#form-error"), text(page, "#video-file-error")) if t]
        assert not problem and time.monotonic() < deadline, (problem, text(page, "#job-text"))
        page.wait_for_timeout(100)
    expect(page.locator("#alerts-table tbody tr")).to_have_count(1)


def test_analysis_results_fit_a_phone(analyze, tmp_path):
    page = analyze
    analyse_the_sample(page)
    expect(page.locator("#alerts")).to_be_visible()
    page.wait_for_timeout(500)  # plotly's responsive resize
    no_sideways_scroll(page)
    # the table keeps its columns and scrolls inside its own box if it must
    scroll = page.locator("#alerts-scroll")
    assert scroll.evaluate("e => getComputedStyle(e).overflowX") == "auto"
    assert scroll.bounding_box()["width"] <= PHONE["width"]
    assert page.locator("#alerts-table thead th").count() == 5
    page.screenshot(path=tmp_path / "analyze-phone.png", full_page=True)
    assert page.errors == []


def test_an_unreadable_video_clears_the_previous_results(analyze, tmp_path):
    page = analyze
    if not page.locator("#results-body").is_visible():
        analyse_the_sample(page)
    assert page.locator("#results-body").is_visible()
    page.check("#source-video")
    junk = {"name": "junk.mp4", "mimeType": "video/mp4", "buffer": b"nope" * 500}
    page.set_input_files("#video-file", files=[junk])
    box = page.locator("#video-file-error")
    box.wait_for(state="visible")
    assert "junk.mp4" in box.inner_text() and "not a video" in box.inner_text()
    expect(page.locator("#results-body")).to_be_hidden()
    expect(page.locator("#results-empty")).to_be_visible()
    assert not page.locator("#alerts").is_visible()
    assert (
        page.locator("#alerts-table tbody tr").count() == 0
        or not page.locator("#alerts-table").is_visible()
    )
    assert not page.locator("#job-status").is_visible()  # no "Done: …" of the old job
    assert page.locator("#pic-color").get_attribute("src") is None
    page.screenshot(path=tmp_path / "analyze-junk.png", full_page=True)
    # the sample is still there to analyse again
    page.check("#source-sample")
    page.locator("#roi-wrap").wait_for(state="visible")
    assert page.errors == []
