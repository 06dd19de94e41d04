"""The /analyze page with moving objects and a counting line, in headless Chromium: a tiny
synthetic clip uploaded through the page, a line typed, the counts and the objects shown."""

from __future__ import annotations

import json
import urllib.request

import pytest
from test_web_browser import analyze, browser, progress_until_done, server, text  # noqa: F401

from flowdir.objects.synthetic import ObjectScene, SceneObject

sync_api = pytest.importorskip("playwright.sync_api")
expect = sync_api.expect


@pytest.fixture(scope="module")
def objects_clip(tmp_path_factory):
    """96×128, 16 frames: one rectangle going right at 5 px/frame, across x = 64."""
    obj = SceneObject(1, "rect", 40, 28, 10, 48, 5.0, 0.0, 11, 80.0)
    path = tmp_path_factory.mktemp("objclip") / "objects.mp4"
    return ObjectScene((96, 128), 16, 25.0, (obj,)).write(path)


def test_objects_and_line_counts_on_the_page(analyze, server, objects_clip):  # noqa: F811
    page = analyze
    page.check("#source-video")
    page.set_input_files("#video-file", files=[objects_clip])
    page.locator("#roi-wrap").wait_for(state="visible")
    assert "128 × 96 px" in text(page, "#source-info")
    # a line outside the frame is refused on the page, naming the field
    page.fill("#line", "V=64,0,64,500")
    page.select_option("#method", "dis-ultrafast")
    page.click("#start-button")
    expect(page.locator("#line-error")).to_be_visible()
    assert "outside" in text(page, "#line-error")
    # drawn on the first frame: a drag after Draw sets the line
    page.fill("#line", "")
    page.click("#line-draw")
    page.locator("#roi-canvas").scroll_into_view_if_needed()
    box = page.locator("#roi-canvas").bounding_box()
    x = box["x"] + box["width"] / 2
    page.mouse.move(x, box["y"] + 0.1 * box["height"])
    page.mouse.down()
    page.mouse.move(x, box["y"] + 0.9 * box["height"], steps=4)
    page.mouse.up()
    assert page.input_value("#line").startswith("line1=64,")
    assert page.locator("#roi").input_value() == ""  # the region was not touched
    page.fill("#line", "V=64,0,64,96")
    with page.expect_response(lambda r: r.url.endswith("/api/v1/jobs") and r.status == 202) as rj:
        page.click("#start-button")
    job = rj.value.json()
    progress_until_done(page)
    with urllib.request.urlopen(f"{server}/api/v1/jobs/{job['id']}/results") as r:
        res = json.load(r)
    s = res["summary"]
    # the counting lines table: one row per heading, the counts the API gives
    expect(page.locator("#lines")).to_be_visible()
    cells = page.locator("#lines-table tbody tr").all_inner_texts()
    want = [c["count"] for c in s["lines"][0]["crossings"]]
    assert len(cells) == 2 and [int(c.split("\t")[2]) for c in cells] == want
    assert all(c.startswith("V") for c in cells)
    # the moving objects table: one row per track, with the lines it crossed
    rows = page.locator("#objects-table tbody tr")
    assert rows.count() == len(s["tracks"])
    if s["tracks"]:
        expect(page.locator("#objects")).to_be_visible()
        expect(page.locator("#tracks-canvas")).to_be_visible()
        for t, row in zip(s["tracks"], rows.all_inner_texts(), strict=True):
            assert row.startswith(f"#{t['id']}")
            assert (", ".join(t["crossed"]) or "—") in row
    # the downloads offer the objects and counts
    kinds = page.locator("#download-list a").evaluate_all("as => as.map(a => a.dataset.kind)")
    assert "counts" in kinds and "objects" in kinds
    if isinstance(s.get("still_s"), (int, float)):
        assert "still" in text(page, "#result-note")
    # narrow screens: nothing scrolls sideways
    page.set_viewport_size({"width": 390, "height": 844})
    # plotly redraws the timeline for the new width a moment after the resize
    for _ in range(40):
        width = page.evaluate("document.documentElement.scrollWidth")
        if width <= 390:
            break
        page.wait_for_timeout(100)
    wide = page.evaluate(
        "[...document.querySelectorAll('body *')]"
        ".filter(e => e.getBoundingClientRect().right > 391)"
        ".slice(0, 5).map(e => e.tagName + '#' + e.id + '.' + e.className)"
    )
    page.set_viewport_size({"width": 1280, "height": 1000})
    assert width <= 390, f"the page scrolls sideways ({width}px): {wide}"
    assert not page.problems, page.problems
