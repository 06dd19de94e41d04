"""Flow files: .flo, KITTI PNG and .npy round trips, known headers, and errors."""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from flowdir import evaluate
from flowdir.field import FlowField
from flowdir.io import read_flow, write_flow
from flowdir.motion import FlowdirError


@pytest.fixture
def field() -> FlowField:
    rng = np.random.default_rng(0)
    dx = rng.normal(0, 20, (7, 9)).astype(np.float32)
    dy = rng.normal(0, 20, (7, 9)).astype(np.float32)
    valid = rng.random((7, 9)) > 0.2
    return FlowField(dx, dy, valid=valid)


def test_flo_round_trip_and_exact_layout(field: FlowField, tmp_path: Path) -> None:
    p = write_flow(tmp_path / "a.flo", field)
    raw = p.read_bytes()
    tag, w, h = struct.unpack("<fii", raw[:12])
    assert (tag, w, h) == (202021.25, 9, 7) and len(raw) == 12 + 7 * 9 * 2 * 4
    # first pixel's (u, v) follow the header, row-major
    u0, v0 = struct.unpack("<ff", raw[12:20])
    assert (u0, v0) == ((field.dx[0, 0], field.dy[0, 0]) if field.valid[0, 0] else (1e10, 1e10))
    back = read_flow(p, dt=0.5)
    np.testing.assert_array_equal(back.valid, field.valid)
    np.testing.assert_array_equal(back.dx[field.valid], field.dx[field.valid])
    np.testing.assert_array_equal(back.dy[field.valid], field.dy[field.valid])
    assert back.dt == 0.5


def test_flo_agrees_with_opencv(field: FlowField, tmp_path: Path) -> None:
    full = FlowField(field.dx, field.dy)
    write_flow(tmp_path / "ours.flo", full)
    theirs = cv2.readOpticalFlow(str(tmp_path / "ours.flo"))
    np.testing.assert_array_equal(theirs, full.to_array())
    cv2.writeOpticalFlow(str(tmp_path / "cv.flo"), full.to_array())
    ours = read_flow(tmp_path / "cv.flo")
    assert ours.valid is None
    np.testing.assert_array_equal(ours.to_array(), full.to_array())


def test_kitti_png_round_trip(field: FlowField, tmp_path: Path) -> None:
    p = write_flow(tmp_path / "a.png", field)
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint16 and img.shape == (7, 9, 3)
    # KITTI: R = u·64 + 2^15, G = v·64 + 2^15, B = valid (OpenCV reads BGR)
    y, x = np.argwhere(field.valid)[0]
    assert img[y, x, 2] == round(field.dx[y, x] * 64 + 32768)
    assert img[y, x, 0] == 1
    back = read_flow(p)
    np.testing.assert_array_equal(back.valid, field.valid)
    err = np.abs(back.to_array() - field.to_array())[field.valid]
    assert err.max() <= 1 / 128 + 1e-6


def test_kitti_rejects_flow_it_cannot_hold(tmp_path: Path) -> None:
    f = FlowField(np.full((4, 4), 600.0), np.zeros((4, 4)))
    with pytest.raises(FlowdirError, match=r"big.png: dx = 600 px .* does not fit a KITTI PNG"):
        write_flow(tmp_path / "big.png", f)


def test_npy_round_trip(field: FlowField, tmp_path: Path) -> None:
    p = write_flow(tmp_path / "a.npy", field)
    arr = np.load(p)
    assert arr.shape == (7, 9, 2) and np.isnan(arr[~field.valid]).all()
    back = read_flow(p)
    np.testing.assert_array_equal(back.valid, field.valid)
    np.testing.assert_array_equal(back.dx[field.valid], field.dx[field.valid])


def test_bad_files_are_named(tmp_path: Path) -> None:
    with pytest.raises(FlowdirError, match=r"x.txt: unknown flow format '.txt'; use .flo"):
        read_flow(tmp_path / "x.txt")
    with pytest.raises(FlowdirError, match=r"missing.flo: no such file"):
        read_flow(tmp_path / "missing.flo")
    bad_tag = tmp_path / "tag.flo"
    bad_tag.write_bytes(struct.pack("<fii", 1.0, 2, 2) + bytes(32))
    with pytest.raises(FlowdirError, match=r"tag.flo: not a .flo file \(tag"):
        read_flow(bad_tag)
    short = tmp_path / "short.flo"
    short.write_bytes(struct.pack("<fii", 202021.25, 4, 3) + bytes(40))
    with pytest.raises(FlowdirError, match=r"short.flo: .flo data truncated: 4×3 needs 108 bytes"):
        read_flow(short)
    header = tmp_path / "header.flo"
    header.write_bytes(struct.pack("<fii", 202021.25, -4, 3))
    with pytest.raises(FlowdirError, match=r"header.flo: bad .flo header: width -4"):
        read_flow(header)
    tiny = tmp_path / "tiny.flo"
    tiny.write_bytes(b"abc")
    with pytest.raises(FlowdirError, match=r"tiny.flo: not a .flo file"):
        read_flow(tiny)
    eight_bit = tmp_path / "gray.png"
    cv2.imwrite(str(eight_bit), np.zeros((4, 4), np.uint8))
    with pytest.raises(FlowdirError, match=r"gray.png: not a KITTI flow PNG"):
        read_flow(eight_bit)
    npy = tmp_path / "flat.npy"
    np.save(npy, np.zeros((4, 4)))
    with pytest.raises(FlowdirError, match=r"flat.npy: a flow .npy holds an \(H, W, 2\)"):
        read_flow(npy)
    with pytest.raises(FlowdirError, match="needs a FlowField"):
        write_flow(tmp_path / "a.flo", np.zeros((4, 4, 2)))


MIDDLEBURY = evaluate.find_middlebury()


@pytest.mark.skipif(MIDDLEBURY is None, reason="Middlebury data (../shared/data/middlebury) absent")
def test_reads_middlebury_flo_files() -> None:
    # Sizes from the data README; Dimetrodon has unknown pixels, Venus has none.
    venus = read_flow(MIDDLEBURY / "Venus" / "flow10.flo")
    assert venus.shape == (380, 420) and venus.valid is None
    dime = read_flow(MIDDLEBURY / "Dimetrodon" / "flow10.flo")
    assert dime.shape == (388, 584)
    assert dime.valid is not None and 0 < (~dime.valid).mean() < 0.2
    raw = (MIDDLEBURY / "Dimetrodon" / "flow10.flo").read_bytes()
    data = np.frombuffer(raw, "<f4", offset=12).reshape(388, 584, 2)
    np.testing.assert_array_equal(~dime.valid, (np.abs(data) > 1e9).any(axis=2))
    assert np.abs(dime.dx[dime.valid]).max() < 10


def test_dense_write_and_separate_mask(tmp_path: Path) -> None:
    from flowdir.io import write_mask

    rng = np.random.default_rng(5)
    valid = rng.random((6, 7)) > 0.3
    f = FlowField(rng.normal(size=(6, 7)), rng.normal(size=(6, 7)), valid=valid)
    for ext in (".flo", ".png", ".npy"):
        holes = read_flow(write_flow(tmp_path / f"h{ext}", f))
        np.testing.assert_array_equal(holes.mask, valid)
        dense = read_flow(write_flow(tmp_path / f"d{ext}", f, unknown=False))
        assert dense.valid is None
        np.testing.assert_allclose(dense.dx, f.dx, atol=1 / 64)

    m = cv2.imread(str(write_mask(tmp_path / "m.png", f)), cv2.IMREAD_UNCHANGED)
    assert m.dtype == np.uint8 and set(np.unique(m)) <= {0, 255}
    np.testing.assert_array_equal(m == 255, valid)
    with pytest.raises(FlowdirError, match=r"use a \.png name"):
        write_mask(tmp_path / "m.flo", f)
