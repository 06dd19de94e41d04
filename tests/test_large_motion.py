"""The large-displacement stage: reach beyond the pyramid, the per-pixel guard, the check."""

from __future__ import annotations

import numpy as np
import pytest

from flowdir import evaluate
from flowdir.estimators import large
from flowdir.motion import FlowdirError


def _shifted(shift: tuple[int, int], shape=(240, 320)):
    a = evaluate.texture(shape, seed=5).astype(np.uint8)
    return a, np.roll(a, (shift[1], shift[0]), axis=(0, 1))


@pytest.mark.parametrize("interpolate", [False, True])
def test_large_displacement_reaches_a_shift_the_pyramid_does_not(interpolate: bool) -> None:
    a, b = _shifted((70, -25))
    f = large.large_displacement(a, b, interpolate=interpolate)
    inner = f[40:-40, 80:-80]
    np.testing.assert_allclose(np.median(inner, axis=(0, 1)), [70, -25], atol=0.5)


def test_fuse_keeps_the_candidate_the_frames_agree_with() -> None:
    a, b = _shifted((9, 4))
    right = np.zeros((*a.shape, 2), np.float32)
    right[..., 0], right[..., 1] = 9, 4
    wrong = np.zeros_like(right)
    half = right.copy()
    half[:, :160] = 0  # wrong on the left half
    out = large.fuse(a, b, [half, wrong, right])
    assert np.median(np.hypot(*(out - right)[30:-30, 30:-30].reshape(-1, 2).T)) == 0
    with pytest.raises(FlowdirError, match="no candidate"):
        large.fuse(a, b, [])


def test_unresolved_fraction_tells_a_found_motion_from_a_missed_one() -> None:
    a, b = _shifted((40, 0))
    found = np.zeros((*a.shape, 2), np.float32)
    found[..., 0] = 40
    # the right 40 px map out of the frame (np.roll wraps them): about 12% of pixels
    assert large.unresolved_fraction(a, b, found) < 0.15
    assert large.unresolved_fraction(a, b, np.zeros_like(found)) > 0.5
    flat = np.full_like(a, 100)
    assert large.unresolved_fraction(flat, flat, found) == 0.0


def test_large_displacement_checks_its_frames() -> None:
    a, _ = _shifted((0, 0))
    with pytest.raises(FlowdirError, match="8-bit gray"):
        large.large_displacement(a, a[:100])
    with pytest.raises(FlowdirError, match="levels"):
        large.large_displacement(a, a, levels=-1)


def test_fuse_on_reduced_copies_keeps_the_right_candidate_and_despeckle_drops_speckles() -> None:
    a, b = _shifted((9, 4))
    right = np.zeros((*a.shape, 2), np.float32)
    right[..., 0], right[..., 1] = 9, 4
    half = right.copy()
    half[:, :160] = 0
    for levels, size in ((1, 31), (2, 15)):
        out = large.fuse(a, b, [half, np.zeros_like(right), right], size=size, levels=levels)
        assert np.median(np.hypot(*(out - right)[30:-30, 30:-30].reshape(-1, 2).T)) == 0
    speckled = right.copy()
    speckled[100, 100] = (-30, 20)
    np.testing.assert_array_equal(large.despeckle(speckled), right)
    with pytest.raises(FlowdirError, match="levels"):
        large.fuse(a, b, [right], levels=-1)
    with pytest.raises(FlowdirError, match="ksize"):
        large.despeckle(right, ksize=7)


def test_unresolved_shares_is_both_checks_from_one_sampling() -> None:
    a, b = _shifted((40, 12))
    found = np.zeros((*a.shape, 2), np.float32)
    found[..., 0], found[..., 1] = 40, 12
    for flow in (found, np.zeros_like(found), found.transpose(2, 0, 1).copy().transpose(1, 2, 0)):
        fraction, cells = large.unresolved_shares(a, b, flow)
        assert fraction == large.unresolved_fraction(a, b, flow)
        assert cells == large.unresolved_cells(a, b, flow)
    # the right flow fails no cell (the strip np.roll wraps around, 12% of the samples,
    # lies beyond the last whole 64 px cell); no flow fails every cell of this texture
    assert large.unresolved_shares(a, b, found)[1] == 0.0
    assert large.unresolved_shares(a, b, np.zeros_like(found))[1] == 1.0


@pytest.mark.parametrize("magnitude", [96.0, 128.0])
def test_dominant_shift_finds_a_large_shift_in_every_direction(magnitude: float) -> None:
    # On reduced copies of a textured frame, cv2.phaseCorrelate's highest peak was often
    # a spurious one near zero (a (83, -48) px shift read (-11, -16) at 1/8 size): the
    # checked candidates must find the true shift in all 12 directions.
    from flowdir.estimators._shift import dominant_shift

    a = evaluate.texture((480, 640), seed=11)
    ra = large._reduce(np.clip(np.round(a), 0, 255).astype(np.uint8), 3)
    for angle in range(0, 360, 30):
        dx, dy = magnitude * np.cos(np.radians(angle)), -magnitude * np.sin(np.radians(angle))
        b = np.clip(np.round(evaluate.fourier_shift(a, dx, dy)), 0, 255).astype(np.uint8)
        gx, gy, ncc = dominant_shift(ra, large._reduce(b, 3))
        assert np.hypot(gx * 8 - dx, gy * 8 - dy) < 12, (angle, gx * 8, gy * 8)
        assert ncc > 0.5


def test_dominant_shift_of_identical_frames_is_zero() -> None:
    from flowdir.estimators._shift import dominant_shift

    a = large._reduce(evaluate.texture((240, 320), seed=2).astype(np.uint8), 2)
    dx, dy, ncc = dominant_shift(a, a)
    assert abs(dx) < 0.5 and abs(dy) < 0.5 and ncc > 0.99
