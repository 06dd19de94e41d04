"""POST /api/v1/flow on synthetic pairs with known motion, and every bad input.

The frames are a band-limited periodic texture and its exact Fourier shift
(flowdir.evaluate), so the true flow is the shift at every pixel; expected
directions are atan2 of it, worked out here with ``math``.
"""

from __future__ import annotations

import base64
import math
import warnings

import cv2
import numpy as np
import pytest

from flowdir.evaluate import fourier_shift, texture
from flowdir.web import create_app

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note that it prefers httpx2
    from fastapi.testclient import TestClient

SHAPE = (96, 128)
SHIFT = (2.0, -1.0)  # px: right and up on screen (y down)
DIRECTION = math.degrees(math.atan2(1.0, 2.0))  # 26.565° right-ccw: up is +90°
SPEED = math.hypot(*SHIFT)  # √5 px per frame


def encode(img, ext=".png"):
    ok, buf = cv2.imencode(ext, np.clip(np.round(img), 0, 255).astype(np.uint8))
    assert ok
    return buf.tobytes()


@pytest.fixture(scope="module")
def pair():
    a = texture(SHAPE, seed=11)
    return encode(a), encode(fourier_shift(a, *SHIFT))


@pytest.fixture(scope="module")
def half_pair():
    """Only the left half moves by SHIFT; the right half stands still."""
    a = texture(SHAPE, seed=12)
    b = a.copy()
    b[:, : SHAPE[1] // 2] = fourier_shift(a, *SHIFT)[:, : SHAPE[1] // 2]
    return encode(a), encode(b)


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with TestClient(create_app(data_dir=tmp_path_factory.mktemp("data"))) as c:
        yield c


def flow(client, frames, **form):
    files = {"frame0": ("a.png", frames[0]), "frame1": ("b.png", frames[1])}
    return client.post("/api/v1/flow", files=files, data=form)  # the default method: balanced


def ok(client, frames, **form):
    r = flow(client, frames, **form)
    assert r.status_code == 200, r.text
    return r.json()


def test_known_shift_per_frame(client, pair):
    r = ok(client, pair)
    assert r["dominant_direction_deg"] == pytest.approx(DIRECTION, abs=0.5)
    assert r["speed"] == pytest.approx(SPEED, rel=0.02)
    assert r["speed_unit"] == "px/frame" and r["dt"] is None
    assert r["coherence"] > 0.99 and r["moving_fraction"] > 0.95
    assert r["description"].startswith("up and to the right")
    assert (r["width"], r["height"]) == (SHAPE[1], SHAPE[0]) and r["method"] == "balanced"
    assert sum(r["histogram"]["fractions"]) == pytest.approx(1.0)


def test_known_shift_with_a_frame_rate_and_other_conventions(client, pair):
    r = ok(client, pair, fps="25")
    assert r["speed"] == pytest.approx(25 * SPEED, rel=0.02) and r["speed_unit"] == "px/s"
    assert r["vx"] == pytest.approx(25 * SHIFT[0], rel=0.03)
    assert r["vy"] == pytest.approx(25 * SHIFT[1], rel=0.03)  # y down: up is negative
    up = ok(client, pair, fps="25", y_axis="up", reference="up-cw")
    assert up["vy"] == pytest.approx(-25 * SHIFT[1], rel=0.03)  # y up: up is positive
    # compass bearing: clockwise from up, so up-and-right at atan(2/1) from north
    assert up["dominant_direction_deg"] == pytest.approx(90 - DIRECTION, abs=0.5)


def test_pictures_are_pngs(client, pair):
    r = ok(client, pair, pictures="true")
    assert set(r["pictures"]) == {"color", "arrows", "rose"}
    for name, url in r["pictures"].items():
        head, data = url.split(",", 1)
        assert head == "data:image/png;base64"
        img = cv2.imdecode(np.frombuffer(base64.b64decode(data), np.uint8), cv2.IMREAD_COLOR)
        assert img is not None, name
        if name != "rose":  # the flow pictures are the frame plus a caption band below
            assert img.shape[1] == SHAPE[1] and img.shape[0] > SHAPE[0]
    assert "pictures" not in ok(client, pair)


def test_roi_selects_the_moving_half(client, half_pair):
    left = ok(client, half_pair, roi="8,8,40,80")
    assert left["dominant_direction_deg"] == pytest.approx(DIRECTION, abs=1.0)
    assert left["roi"] == {"rect": [8, 8, 40, 80]}
    right = ok(client, half_pair, roi="80,8,40,80", camera="none")
    assert right["speed"] < 0.2 * SPEED  # the still half: (almost) nothing moves


def test_expected_direction(client, pair):
    r = ok(client, pair, expect="30±10")
    e = r["expected"]
    assert e["direction_deg"] == 30 and e["tolerance_deg"] == 10 and e["within"] is True
    assert e["deviation_deg"] == pytest.approx(DIRECTION - 30, abs=0.5)
    assert ok(client, pair, expect="-150±20")["expected"]["within"] is False


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        ({"frame1": None}, "frame1", "required"),
        ({"frame0": ("notes.txt", b"hello, no picture", "text/plain")}, "frame0", "not an image"),
        ({"frame0": ("a.png", b"", "image/png")}, "frame0", "empty"),
        ({"frame1": "small"}, "frame1", "differs"),
        ({"frame0": "tiny", "frame1": "tiny"}, "frame0", "at least"),
        ({"method": "nope"}, "method", "not known"),
        ({"reference": "sideways"}, "reference", "right-ccw"),
        ({"roi": "1,2"}, "roi", "expected x,y,w,h"),
        ({"roi": "500,500,10,10"}, "roi", "outside"),
        ({"dt": "0"}, "dt", "greater than 0"),
        ({"dt": "0.04", "fps": "25"}, "fps", "not both"),
        ({"expect": "north"}, "expect", "90±30"),
        ({"camera": "shaky"}, "camera", "affine"),
        ({"bins": "2"}, "bins", "greater than or equal to 4"),
    ],
)
def test_bad_input_names_the_field(client, pair, change, field, words):
    small = encode(texture((64, 64), seed=1))
    tiny = encode(np.full((8, 8), 128.0))
    files = {"frame0": ("a.png", pair[0], "image/png"), "frame1": ("b.png", pair[1], "image/png")}
    data = {}
    for key, value in change.items():
        if key in files:
            if value is None:
                del files[key]
            elif value == "small":
                files[key] = ("s.png", small, "image/png")
            elif value == "tiny":
                files[key] = ("t.png", tiny, "image/png")
            else:
                files[key] = value
        else:
            data[key] = value
    r = client.post("/api/v1/flow", files=files, data=data)
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["field"] == field and words in body["message"], body


def test_too_large(tmp_path, pair):
    with TestClient(create_app(data_dir=tmp_path / "data", max_upload_mb=0.05)) as c:
        big = encode(np.random.default_rng(0).uniform(0, 255, (400, 400)))  # ~160 kB of noise
        files = {"frame0": ("a.png", big, "image/png"), "frame1": ("b.png", big, "image/png")}
        r = c.post("/api/v1/flow", files=files)
        assert r.status_code == 413 and r.json()["field"] == "frame0"
        assert ok(c, pair)["speed"] > 0  # small ones still pass
