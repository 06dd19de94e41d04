"""flowdir._cells: the evidence grid's shortcuts give the plain computation's values exactly."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from flowdir._cells import FlowGrid, _every, _flow_tests, _framed, _mean32
from flowdir.camera import CameraMotion, _expansion


@pytest.mark.parametrize("shape", [(1,), (17,), (3072,), (120, 160), (239, 314)])
def test_mean32_is_ndarray_mean_bit_for_bit(shape):
    rng = np.random.default_rng(sum(shape))
    for scale in (1e-3, 1.0, 255.0):
        a = (rng.standard_normal(shape) * scale + scale).astype(np.float32)
        for v in (a, a[::2] if a.ndim == 1 else a[::3, 1::2]):
            got, want = _mean32(v), v.mean()
            assert got.dtype == np.float32 and got.tobytes() == want.tobytes()
    d = rng.standard_normal(50)  # float64: numpy's own mean
    assert _mean32(d) == d.mean()


def test_every_is_the_resize_and_scale_it_replaced():
    rng = np.random.default_rng(3)
    a = rng.standard_normal((480, 640)).astype(np.float32) * 7
    for s in (2, 4):
        old = cv2.resize(a, (640 // s, 480 // s), interpolation=cv2.INTER_NEAREST)
        old *= np.float32(0.5)
        assert np.array_equal(_every(a, s, np.float32(0.5)), old)
    assert np.array_equal(_every(a.astype(np.float64), 2, None), a[::2, ::2])


def test_window_from_a_lattice_equals_a_direct_read():
    rng = np.random.default_rng(4)
    dx = rng.standard_normal((241, 319)).astype(np.float32)
    dy = rng.standard_normal((241, 319)).astype(np.float32)
    valid = rng.random((241, 319)) > 0.1
    fresh = FlowGrid(dx, dy, valid, (121, 160), 2)
    cached = FlowGrid(dx, dy, valid, (121, 160), 2)
    cached.lattice(2)
    for args in [
        (0, 121, 0, 160, 4),
        (2, 119, 4, 158, 6),
        (0, 121, 0, 160, 5),
        (2, 119, 2, 158, 3),
    ]:
        for a, b in zip(fresh.window(*args), cached.window(*args), strict=True):
            assert a.shape == b.shape and np.array_equal(a, b)


@pytest.mark.parametrize("density", [0.01, 0.2, 0.6])
@pytest.mark.parametrize("null", ["none", "scalar", "array"])
def test_flow_tests_sparse_path_equals_dense(density, null):
    rng = np.random.default_rng(int(density * 100))
    h, w = 60, 80
    sl = (slice(5, 55), slice(3, 77))
    cells = (50, 74)
    rn = rng.random((h, w), np.float32)[sl] * 8
    rf = rng.random(cells, np.float32) * 8
    fx = rng.standard_normal(cells).astype(np.float32)
    fy = rng.standard_normal(cells).astype(np.float32)
    if null == "none":
        cx = cy = None
    elif null == "scalar":
        cx, cy = np.float32(0.2), np.float32(-0.1)
    else:
        cx = rng.standard_normal((h, w)).astype(np.float32) * 0.3
        cy = rng.standard_normal((h, w)).astype(np.float32) * 0.3
    m0 = rng.random(cells) < density
    mf = np.float32(0.125)
    ux = fx if cx is None else fx - (cx[sl] if np.ndim(cx) else cx)
    uy = fy if cy is None else fy - (cy[sl] if np.ndim(cy) else cy)
    want = m0 & (rf < rn * np.float32(0.5)) & (ux * ux + uy * uy > mf * mf)
    big = np.zeros((h, w), bool)
    big[sl] = m0
    _flow_tests(big[sl], rf, rn, fx, fy, cx, cy, sl, 0.5, mf)
    assert np.array_equal(big[sl], want) and not big[:5].any() and not big[55:].any()


def test_framed_is_nan_around_its_values():
    v = np.arange(12, dtype=np.float32).reshape(3, 4)
    out = _framed(v, (6, 7), (slice(2, 5), slice(1, 5)))
    want = np.full((6, 7), np.nan, np.float32)
    want[2:5, 1:5] = v
    assert np.array_equal(out, want, equal_nan=True)


def test_uint16_blob_labels_equal_int32_ones():
    rng = np.random.default_rng(5)
    k = np.ones((5, 5), np.uint8)
    for p in (0.002, 0.01, 0.05):
        d = cv2.dilate((rng.random((239, 314)) < p).astype(np.uint8), k)
        a = cv2.connectedComponentsWithStats(d, connectivity=8)
        b = cv2.connectedComponentsWithStats(d, connectivity=8, ltype=cv2.CV_16U)
        assert a[0] == b[0] and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])


def test_affine_null_parts_sum_to_the_camera_flow():
    cam = CameraMotion("affine", [[1.001, 0.002, -2.5], [-0.001, 0.999, 0.75], [0, 0, 1]],
                       0, 0, 0, 0, 0, 1, 1)  # fmt: skip
    ox, oy = cam.flow((120, 160), 2)
    p = cam._affine_parts((120, 160), 2)
    assert np.array_equal(p[0] + p[1], ox) and np.array_equal(p[2] + p[3], oy)
    homog = CameraMotion("homography", [[1, 0, 1], [0, 1, 0], [1e-4, 0, 1]], 0, 0, 0, 0, 0, 1, 1)
    assert homog._affine_parts((120, 160), 2) is None


def test_expansion_radial_and_parallel():
    h, w = 120, 160
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    fx, fy = (xs - 80) * 0.05, (ys - 60) * 0.05
    cells = fx * fx + fy * fy > 0.25  # moving cells (the still centre left out)
    out = _expansion(fx, fy, cells, 2)
    assert out is not None and out[0] == 1 and out[1] > 0.9
    assert (
        _expansion(np.full((h, w), 2.0, np.float32), np.full((h, w), 0.5, np.float32), cells)
        is None
    )
