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
