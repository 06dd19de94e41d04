"""Circular statistics against closed forms (Mardia & Jupp) and constructed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flowdir import circular
from flowdir.motion import FlowdirError, unit_vector


def vectors(angles_deg, lengths=None):
    a = np.radians(np.asarray(angles_deg, float))
    r = np.ones_like(a) if lengths is None else np.asarray(lengths, float)
    return r * np.cos(a), -r * np.sin(a)  # right-ccw on screen, image axes (y down)


def test_wraparound_179_and_minus_179_is_180():
    dx, dy = vectors([179, -179])
    m = circular.mean_direction(dx, dy)
    assert m.direction == pytest.approx(180)
    assert m.coherence == pytest.approx(math.cos(math.radians(1)))


def test_two_directions_closed_form():
    theta = 30.0
    dx, dy = vectors([10 + theta, 10 - theta])
    m = circular.mean_direction(dx, dy, weights="count")
    r = math.cos(math.radians(theta))
    assert m.direction == pytest.approx(10)
    assert m.coherence == pytest.approx(r)
    assert m.spread == pytest.approx(math.degrees(math.sqrt(-2 * math.log(r))))


def test_magnitude_weighting_differs_from_count():
    dx, dy = vectors([0, 90], lengths=[3, 1])
    mag = circular.mean_direction(dx, dy)  # direction of the sum (3, 1 up)
    cnt = circular.mean_direction(dx, dy, weights="count")
    assert mag.direction == pytest.approx(math.degrees(math.atan2(1, 3)))
    assert cnt.direction == pytest.approx(45)
    assert mag.coherence == pytest.approx(math.hypot(3, 1) / 4)
    w = circular.mean_direction(dx, dy, weights=[1, 3])  # explicit weights
    assert w.direction == pytest.approx(math.degrees(math.atan2(3, 1)))


def test_cancelling_vectors_have_no_direction():
    dx, dy = vectors([0, 180])
    m = circular.mean_direction(dx, dy)
    assert math.isnan(m.direction) and m.coherence == pytest.approx(0, abs=1e-12)
    assert math.isinf(m.spread)


def test_mask_and_noise_floor():
    dx, dy = vectors([0, 90, 180], lengths=[1, 1, 0.01])
    assert circular.mean_direction(
        dx, dy, mask=[True, False, True], noise_floor=0.1
    ).direction == pytest.approx(0)
    assert circular.mean_direction(dx, dy, noise_floor=0.1).count == 2


def test_mean_angle_and_reference():
    m = circular.mean_angle([350, 10], reference="up-cw")
    assert m.direction == pytest.approx(0, abs=1e-9)
    assert math.isnan(circular.mean_angle([np.nan]).direction)
    assert circular.mean_angle([170, -170, np.nan]).direction == pytest.approx(180)


def test_smooth_does_not_break_at_the_wrap():
    series = np.array([178, -179, 179, -178, 177, -179, 179], float)
    s = circular.smooth(series, 3)
    assert np.all(np.abs(np.abs(s) - 180) < 3)  # near ±180, never near 0
    # a naive moving average would give about 0° for such a window
    assert abs(np.convolve(series, np.ones(3) / 3, mode="same")[3]) < 60


def test_smooth_skips_undefined_samples():
    s = circular.smooth([10, np.nan, 20, np.nan, np.nan, np.nan], 3)
    assert s[1] == pytest.approx(15, abs=1e-9)
    assert math.isnan(s[4])


def test_histogram_bins_centred_on_zero():
    dx, dy = vectors([0, 44, 46, 90, 180, -90, -1], lengths=[1, 2, 3, 4, 5, 6, 7])
    h = circular.histogram(dx, dy, bins=4)
    assert h.centers.tolist() == [0, 90, 180, -90]
    # 0°, 44°, −1° fall in the bin around 0°; 46° and 90° around 90°
    assert h.values.tolist() == pytest.approx([1 + 2 + 7, 3 + 4, 5, 6])
    c = circular.histogram(dx, dy, bins=4, weights="count")
    assert c.values.tolist() == [3, 2, 1, 1]
    assert c.fractions.sum() == pytest.approx(1)


def test_histogram_ignores_still_vectors_and_follows_reference():
    dx, dy = vectors([0, 90], lengths=[1, 0.0])
    h = circular.histogram(dx, dy, bins=8, weights="count", reference="up-cw")
    # moving right is 90° as a bearing: the third bin (centre 90°)
    assert h.values.tolist() == [0, 0, 1, 0, 0, 0, 0, 0]


def test_errors():
    with pytest.raises(FlowdirError, match="bins"):
        circular.histogram([1], [0], bins=0)
    with pytest.raises(FlowdirError, match="weights"):
        circular.mean_direction([1], [0], weights="area")
    with pytest.raises(FlowdirError, match="window"):
        circular.smooth([1.0], 0)
    with pytest.raises(FlowdirError, match="mask"):
        circular.mean_direction([1, 2], [0, 0], mask=[True])


def test_unit_vector_roundtrip_through_mean():
    for a in (-170.0, -45.0, 0.0, 33.0, 180.0):
        ux, uy = unit_vector(a)
        assert circular.mean_direction([ux], [uy]).direction == pytest.approx(
            a if a != -180 else 180
        )


# --- direction modes (issue 12) ---------------------------------------------------


def test_modes_two_opposite_streams_at_their_true_angles():
    from flowdir.circular import modes

    rng = np.random.default_rng(0)
    a = np.r_[rng.normal(92, 8, 500), rng.normal(-88, 8, 500)]
    ms = modes(a)
    assert len(ms) == 2
    got = sorted((round(m.direction), round(m.share, 2)) for m in ms)
    assert got[0][0] == pytest.approx(-88, abs=2) and got[1][0] == pytest.approx(92, abs=2)
    assert got[0][1] == got[1][1] == 0.5
    assert all(m.coherence > 0.95 for m in ms)


def test_modes_one_spread_stream_is_one_mode():
    from flowdir.circular import modes

    rng = np.random.default_rng(1)
    ms = modes(rng.normal(30, 35, 3000))
    assert len(ms) == 1 and ms[0].share == 1.0
    assert ms[0].direction == pytest.approx(30, abs=3)


def test_modes_three_streams_weights_share_and_separation():
    from flowdir.circular import modes

    rng = np.random.default_rng(2)
    a = np.r_[rng.normal(0, 8, 400), rng.normal(120, 8, 300), rng.normal(-120, 8, 300)]
    ms = modes(a)
    assert [round(m.share, 1) for m in ms] == [0.4, 0.3, 0.3]
    assert sorted(round(m.direction / 10) * 10 for m in ms) == [-120, 0, 120]
    # weights count, and a stream under 15 % is no mode
    w = np.r_[np.ones(400), np.full(300, 0.1), np.full(300, 0.1)]
    assert len(modes(a, weights=w)) == 1
    # two streams 30° apart (< 45°) are one mode; wrap-around at ±180 is one mode
    assert len(modes(np.r_[rng.normal(0, 3, 500), rng.normal(30, 3, 500)])) == 1
    assert len(modes(np.r_[rng.normal(178, 3, 500), rng.normal(-178, 3, 500)])) == 1
    assert modes([np.nan, np.nan]) == []
