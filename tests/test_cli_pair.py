"""`flowdir pair`: two images with known motion → direction, speed, camera, files."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

from flowdir import evaluate, io


@pytest.fixture(scope="module")
def frames(tmp_path_factory):
    d = tmp_path_factory.mktemp("pair")
    a = evaluate.texture((120, 160), seed=3)
    b = evaluate.fourier_shift(a, 2.0, -1.0)  # 2 px right, 1 px up on screen
    for name, img in (("a.png", a), ("b.png", b)):
        cv2.imwrite(str(d / name), np.clip(np.round(img), 0, 255).astype(np.uint8))
    cv2.imwrite(str(d / "small.png"), np.zeros((50, 60), np.uint8))
    (d / "notes.png").write_text("not an image")
    return d


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "flowdir", "pair", *map(str, args)], capture_output=True, text=True
    )


def test_json_has_the_documented_keys_and_the_true_motion(frames):
    p = run(frames / "a.png", frames / "b.png", "--fps", "25", "--json")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    for key in (
        "dominant_direction_deg",
        "speed",
        "speed_unit",
        "coherence",
        "moving_fraction",
        "camera",
        "method",
        "ms",
    ):
        assert key in r
    assert r["dominant_direction_deg"] == pytest.approx(math.degrees(math.atan2(1, 2)), abs=0.5)
    assert r["speed"] == pytest.approx(math.hypot(2, 1) * 25, rel=0.02)
    assert r["speed_unit"] == "px/s" and r["method"] == "balanced"
    assert r["coherence"] > 0.99 and r["moving_fraction"] > 0.95
    # the whole frame moves: the global fit takes it for the camera, objects stay still
    assert r["camera"]["dx"] == pytest.approx(2, abs=0.05)
    assert r["camera"]["dy"] == pytest.approx(-1, abs=0.05)
    assert r["vx"] == pytest.approx(50, rel=0.02) and r["vy"] == pytest.approx(-25, rel=0.02)


def test_per_frame_y_up_and_reference(frames):
    p = run(
        frames / "a.png",
        frames / "b.png",
        "--json",
        "--y-axis",
        "up",
        "--reference",
        "up-cw",
        "--camera",
        "none",
    )
    r = json.loads(p.stdout)
    assert r["speed_unit"] == "px/frame" and r["speed"] == pytest.approx(math.hypot(2, 1), rel=0.02)
    assert r["dominant_direction_deg"] == pytest.approx(90 - 26.565, abs=0.5)  # a bearing
    assert r["vy"] == pytest.approx(1, rel=0.05)  # y up: moving up is positive
    assert r["camera"] is None


def test_roi_and_saved_files(frames, tmp_path):
    flo, prefix = tmp_path / "f.flo", tmp_path / "vis"
    p = run(
        frames / "a.png",
        frames / "b.png",
        "--roi",
        "10,10,50,40",
        "--save-flow",
        flo,
        "--save-vis",
        prefix,
        "--json",
    )
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["roi"]["rect"] == [10, 10, 50, 40]
    f = io.read_flow(flo)
    assert f.shape == (120, 160) and np.median(f.dx) == pytest.approx(2, abs=0.05)
    for name in ("color", "arrows", "rose"):
        assert (tmp_path / f"vis_{name}.png").read_bytes()[:4] == b"\x89PNG"


def test_readable_table(frames):
    p = run(frames / "a.png", frames / "b.png", "--dt", "0.04")
    assert p.returncode == 0
    assert "direction" in p.stdout and "up and to the right" in p.stdout and "px/s" in p.stdout


@pytest.mark.parametrize(
    ("files", "extra", "words"),
    [
        (("a.png", "missing.png"), [], "frame1"),
        (("a.png", "small.png"), [], "frame1"),
        (("notes.png", "b.png"), [], "frame0"),
        (("a.png", "b.png"), ["--method", "magic"], "magic"),
        (("a.png", "b.png"), ["--roi", "1,2"], "x,y,w,h"),
        (("a.png", "b.png"), ["--dt", "0"], "dt"),
        (("a.png", "b.png"), ["--save-flow", "/no/such/dir/f.flo"], "f.flo"),
    ],
)
def test_errors_are_one_line_exit_2(frames, files, extra, words):
    p = run(*(frames / f for f in files), *extra)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and words in p.stderr, p.stderr


def test_save_flow_is_dense_and_the_mask_is_its_own_file(tmp_path):
    # the left and right 16 px of frame1 are noise: there the backward flow does not
    # undo the forward one, and those pixels fail the forward–backward check
    a = evaluate.texture((120, 160), seed=4)
    b = evaluate.fourier_shift(a, 3.0, 0.0)
    b[:, :16] = b[:, -16:] = np.random.default_rng(0).uniform(0, 255, (120, 16))
    for name, img in (("a.png", a), ("b.png", b)):
        cv2.imwrite(str(tmp_path / name), np.clip(np.round(img), 0, 255).astype(np.uint8))
    flo, mask, holes = tmp_path / "f.flo", tmp_path / "m.png", tmp_path / "h.flo"
    p = run(tmp_path / "a.png", tmp_path / "b.png", "--save-flow", flo, "--save-mask", mask,
            "--json")  # fmt: skip
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["flow_file"] == str(flo) and r["mask_file"] == str(mask)
    f = io.read_flow(flo)
    assert f.valid is None  # dense: no 1e10 "unknown" pixels
    m = cv2.imread(str(mask), cv2.IMREAD_UNCHANGED)
    assert m.shape == (120, 160) and set(np.unique(m)) == {0, 255}
    p = run(tmp_path / "a.png", tmp_path / "b.png", "--save-flow", holes, "--mark-unknown")
    assert p.returncode == 0, p.stderr
    np.testing.assert_array_equal(io.read_flow(holes).mask, m == 255)  # the old output
    p = run(tmp_path / "a.png", tmp_path / "b.png", "--no-consistency", "--save-flow", holes,
            "--save-mask", mask, "--mark-unknown")  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert io.read_flow(holes).valid is None
    assert (cv2.imread(str(mask), cv2.IMREAD_UNCHANGED) == 255).all()
    help_text = run("--help").stdout
    assert "--save-mask" in help_text and "dense" in help_text


def test_save_mask_needs_png(frames, tmp_path):
    p = run(frames / "a.png", frames / "b.png", "--save-mask", tmp_path / "m.flo")
    assert p.returncode == 2 and "png" in p.stderr
