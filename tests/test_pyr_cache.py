"""The half-resolution copy of a read-only (video) frame is made once and is exact."""

import cv2
import numpy as np

from flowdir import evaluate
from flowdir.estimators import estimate
from flowdir.estimators._frames import pyr_down


def test_read_only_frames_are_reduced_once_and_exactly():
    a = evaluate.texture((96, 128), seed=2).astype(np.uint8)
    assert pyr_down(a) is not pyr_down(a)  # writeable: may change, reduced afresh
    a.flags.writeable = False
    first = pyr_down(a)
    assert pyr_down(a) is first and not first.flags.writeable
    assert np.array_equal(first, cv2.pyrDown(a))
    b = a.copy()  # another array, same pixels: its own entry
    b.flags.writeable = False
    assert pyr_down(b) is not first


def test_fast_flow_is_the_same_on_read_only_frames():
    a = evaluate.texture((240, 320), seed=4).astype(np.uint8)
    b = np.ascontiguousarray(evaluate.fourier_shift(a, 2.5, -1.0).clip(0, 255).astype(np.uint8))
    ref = estimate(a, b, method="fast").to_array()
    a.flags.writeable = b.flags.writeable = False
    for _ in range(2):  # cold, then from the cache
        assert np.array_equal(estimate(a, b, method="fast").to_array(), ref)


def test_halved_flow_is_doubled_and_its_planes_are_the_fields_own():
    from flowdir.estimators import refine
    from flowdir.field import FlowField

    a = evaluate.texture((120, 160), seed=1).astype(np.uint8)
    yy, xx = np.mgrid[0:60, 0:80].astype(np.float32)

    def linear(s0, s1):  # a half-resolution flow that bilinear resizing keeps linear
        assert s0.shape == (60, 80)
        return np.dstack([0.1 * xx + 1.0, -0.05 * yy + 0.5]).astype(np.float32)

    flow = refine.halved(linear, a, a)
    assert flow.shape == (120, 160, 2) and flow.dtype == np.float32
    # full-res pixel x sits at half-res (x + 0.5) / 2 - 0.5; vectors double
    y, x = np.mgrid[0:120, 0:160].astype(np.float32)
    inner = (slice(2, -2), slice(2, -2))
    np.testing.assert_allclose(
        flow[..., 0][inner], 2 * (0.1 * ((x + 0.5) / 2 - 0.5) + 1.0)[inner], atol=1e-5
    )
    np.testing.assert_allclose(
        flow[..., 1][inner], 2 * (-0.05 * ((y + 0.5) / 2 - 0.5) + 0.5)[inner], atol=1e-5
    )
    f = FlowField.from_array(flow)
    # the field's dx, dy are the planes the resize wrote, not copies
    assert np.shares_memory(f.dx, flow) and np.shares_memory(f.dy, flow)
    assert f.dx.flags.c_contiguous and f.dy.flags.c_contiguous
