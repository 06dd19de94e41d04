"""FlowField statistics on constructed fields with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flowdir.field import (
    FlowField,
    Region,
    estimate_noise_floor,
    forward_backward_mask,
    grid_regions,
)
from flowdir.motion import FlowdirError

H, W = 120, 160


def block_field(bx=2.0, by=0.0, bg=(0.0, 0.0), box=(40, 30, 60, 40), dt=None):
    """Background moving by ``bg``, a box (x, y, w, h) moving by (bx, by)."""
    dx = np.full((H, W), bg[0], np.float32)
    dy = np.full((H, W), bg[1], np.float32)
    x, y, w, h = box
    dx[y : y + h, x : x + w] = bx
    dy[y : y + h, x : x + w] = by
    return FlowField(dx, dy, dt=dt)


def test_shape_errors():
    with pytest.raises(FlowdirError, match="2-D"):
        FlowField(np.zeros((3, 4)), np.zeros((4, 3)))
    with pytest.raises(FlowdirError, match="valid"):
        FlowField(np.zeros((3, 4)), np.zeros((3, 4)), valid=np.ones((2, 2), bool))
    with pytest.raises(FlowdirError, match="dt"):
        FlowField(np.zeros((3, 4)), np.zeros((3, 4)), dt=0)
    with pytest.raises(FlowdirError, match=r"\(H, W, 2\)"):
        FlowField.from_array(np.zeros((3, 4)))


def test_moving_box_over_still_background():
    f = block_field(bx=2.0, by=-2.0, dt=0.5)
    s = f.statistics(noise_floor=0.1)
    assert s.dominant_direction == pytest.approx(45)  # dy < 0 is up on screen
    assert s.coherence == pytest.approx(1)
    assert s.moving_fraction == pytest.approx(60 * 40 / (H * W))
    assert s.speed_median == pytest.approx(math.hypot(2, 2) / 0.5)
    assert s.speed_unit == "px/s"
    assert s.compass == "NE"
    d = s.to_dict()
    assert d["dominant_direction_deg"] == pytest.approx(45) and d["speed_unit"] == "px/s"


def test_nothing_moves():
    s = block_field(bx=0.0).statistics()
    assert math.isnan(s.dominant_direction) and not s.moving
    assert s.speed_median == 0 and s.moving_fraction == 0
    assert s.to_dict()["dominant_direction_deg"] is None
    assert s.description.startswith("no motion")


def test_wraparound_in_a_field():
    a = np.radians(179.0)
    dx = np.full((H, W), math.cos(a), np.float32)
    dy = np.full((H, W), -math.sin(a), np.float32)
    dy[:, : W // 2] *= -1  # left half moves at −179°
    s = FlowField(dx, dy).statistics()
    assert s.dominant_direction == pytest.approx(180, abs=1e-4)


def test_magnitude_weighting():
    # half the pixels move right by 3 px, half up by 1 px: the mean follows the long ones
    dx = np.zeros((H, W), np.float32)
    dy = np.zeros((H, W), np.float32)
    dx[: H // 2] = 3
    dy[H // 2 :] = -1
    s = FlowField(dx, dy).statistics()
    # two streams 90° apart: the main mode (by magnitude, 75 %) is the direction
    # (issue 12), the other is the second mode
    assert s.dominant_direction == pytest.approx(0.0, abs=1e-4)
    assert s.direction_share == pytest.approx(0.75, abs=1e-3)
    assert s.direction2 == pytest.approx(90.0, abs=1e-4)
    assert s.direction2_share == pytest.approx(0.25, abs=1e-3)
    # within one mode (30° apart) the mean follows the long vectors
    dy2 = np.where(dy < 0, -math.tan(math.radians(30)), 0).astype(np.float32)
    dx2 = np.where(dy < 0, 1.0, dx).astype(np.float32)
    s = FlowField(dx2, dy2).statistics()
    want = math.degrees(math.atan2(-dy2.sum(), dx2.sum()))
    assert s.dominant_direction == pytest.approx(want, abs=1e-3)
    assert s.direction_share == 1.0 and math.isnan(s.direction2)
    h = FlowField(dx, dy).histogram(bins=4, weights="count")
    assert h.values.tolist() == [H * W / 2, H * W / 2, 0, 0]


def test_invalid_pixels_are_left_out_by_default():
    f = block_field(bx=2.0, bg=(-1.0, 0.0))
    valid = np.zeros((H, W), bool)
    valid[30:70, 40:100] = True  # only the box is trusted
    f.valid = valid
    s = f.statistics(noise_floor=0.1)
    assert s.dominant_direction == pytest.approx(0)
    assert s.valid_fraction == pytest.approx(60 * 40 / (H * W))
    everything = f.statistics(noise_floor=0.1, use_valid=False)
    assert everything.dominant_direction == pytest.approx(180)  # background dominates


def test_rectangle_and_polygon_regions():
    f = block_field(bx=0.0, by=3.0, bg=(1.0, 0.0))
    inside = f.statistics(region=Region.parse("40,30,60,40"), noise_floor=0.1)
    assert inside.dominant_direction == pytest.approx(-90)
    poly = Region.parse("0,0 30,0 30,20 0,20")
    assert f.statistics(region=poly, noise_floor=0.1).dominant_direction == pytest.approx(0)
    assert poly.mask((H, W)).sum() == pytest.approx(31 * 21, rel=0.05)
    named = Region.parse("lane=10,10,5,5")
    assert named.name == "lane" and named.rect == (10, 10, 5, 5)


def test_grid_statistics():
    dx = np.zeros((H, W), np.float32)
    dy = np.zeros((H, W), np.float32)
    dx[:, W // 2 :] = 2  # right half moves right
    dy[: H // 2, : W // 2] = 2  # top-left moves down
    cells = FlowField(dx, dy).grid_statistics(2, 2, noise_floor=0.1)
    dirs = [s.dominant_direction for _, s in cells]
    assert dirs[0] == pytest.approx(-90) and dirs[1] == pytest.approx(0)
    assert math.isnan(dirs[2]) and dirs[3] == pytest.approx(0)
    assert [r.name for r, _ in cells] == ["r0c0", "r0c1", "r1c0", "r1c1"]
    assert sum(r.mask((H, W)).sum() for r in grid_regions((H, W), 3, 7)) == H * W


@pytest.mark.parametrize(
    ("text", "words"),
    [("1,2,3", "x,y,w,h"), ("a,b,c,d", "x,y,w,h"), ("0,0,0,5", "width"), ("0,0 1,1", "3 vertices")],
)
def test_bad_regions(text, words):
    with pytest.raises(FlowdirError, match=words):
        Region.parse(text)


def test_region_outside_the_frame():
    with pytest.raises(FlowdirError, match="outside"):
        block_field().statistics(region=Region.parse("500,500,10,10"))


def test_camera_pan_and_object_split():
    # the camera pans right: the scene moves 3 px left; a car drives right at 2 px/frame
    # relative to the scene, so it moves −3 + 2 = −1 px in the image
    f = block_field(bx=-1.0, by=0.0, bg=(-3.0, 0.0))
    s = f.statistics(camera="affine", noise_floor=0.1)
    assert s.dominant_direction == pytest.approx(180)  # raw: everything moves left
    assert s.camera.dx == pytest.approx(-3, abs=1e-3) and s.camera.dy == pytest.approx(0, abs=1e-3)
    assert s.camera.direction == pytest.approx(180)
    assert s.camera.inlier_fraction > 0.8
    assert s.objects.dominant_direction == pytest.approx(0, abs=1e-3)  # the car goes right
    assert s.objects.speed_median == pytest.approx(2, abs=1e-3)
    assert s.objects.moving_fraction == pytest.approx(60 * 40 / (H * W), rel=0.01)


def test_camera_rotation_and_zoom():
    theta, k = math.radians(2.0), 1.03
    cx, cy = (W - 1) / 2, (H - 1) / 2
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    # rotate counter-clockwise on screen (y down: the rotation matrix has −sin in row 1)
    x1 = cx + k * (math.cos(theta) * (xs - cx) + math.sin(theta) * (ys - cy))
    y1 = cy + k * (-math.sin(theta) * (xs - cx) + math.cos(theta) * (ys - cy))
    f = FlowField((x1 - xs).astype(np.float32), (y1 - ys).astype(np.float32))
    for model in ("affine", "homography"):
        cam = f.statistics(camera=model, noise_floor=0.01).camera
        assert cam.rotation == pytest.approx(2.0, abs=1e-3)
        assert cam.scale == pytest.approx(k, abs=1e-4)
        assert abs(cam.dx) < 1e-3 and abs(cam.dy) < 1e-3
        assert math.isnan(cam.direction)  # the centre does not move


def test_compensate():
    f = block_field(bx=-1.0, bg=(-3.0, 0.0))
    cam = f.statistics(camera="affine", noise_floor=0.1).camera
    r = f.compensate(cam)
    assert np.allclose(r.dx[0, 0], 0, atol=1e-3) and np.allclose(r.dx[40, 50], 2, atol=1e-3)


def test_noise_floor_estimate_from_white_noise():
    rng = np.random.default_rng(3)
    sigma = 0.03
    dx = rng.normal(0, sigma, (240, 320)).astype(np.float32)
    dy = rng.normal(0, sigma, (240, 320)).astype(np.float32)
    dx[50:150, 50:150] += 2.5  # real motion does not inflate the estimate
    floor = estimate_noise_floor(FlowField(dx, dy))
    assert floor == pytest.approx(4 * sigma, rel=0.05)
    s = FlowField(dx, dy).statistics()
    assert s.moving_fraction == pytest.approx(100 * 100 / (240 * 320), rel=0.01)


def test_noise_floor_never_below_minimum():
    assert estimate_noise_floor(block_field()) == pytest.approx(0.05)


def test_forward_backward_mask():
    fwd = block_field(bx=2.0, bg=(2.0, 0.0))
    bwd = block_field(bx=-2.0, bg=(-2.0, 0.0))
    bwd.dx[80:100, 100:120] = 5.0  # these pixels disagree (an occlusion, say)
    m = forward_backward_mask(fwd, bwd)
    assert m[10, 10] and m[40, 50]
    assert not m[90, 105]  # lands in the disagreeing patch (x + 2)
    assert not m[:, W - 2 :].any()  # flow leaves the frame


def test_motion_of_a_field_y_up_only_flips_vy():
    f = block_field(bx=1.0, by=1.0, dt=1.0)
    down, up = f.motion(), f.motion(y_axis="up")
    assert down.vy[40, 50] == 1 and up.vy[40, 50] == -1
    assert down.direction[40, 50] == up.direction[40, 50] == pytest.approx(-45)


def test_moving_mask_min_area_and_still_stats():
    # two boxes moving opposite ways: the direction is the main mode's, not their mean
    dx = np.zeros((H, W), np.float32)
    dy = np.zeros((H, W), np.float32)
    dy[10:40, 10:40] = -3.0  # up, 900 px
    dy[50:70, 60:90] = 3.0  # down, 600 px
    dx[80:, :] = 0.3  # "noise" the mask says does not move
    mask = np.zeros((H // 2, W // 2), bool)
    mask[5:20, 5:20] = mask[25:35, 30:45] = True
    s = FlowField(dx, dy).statistics(moving=mask, moving_step=2)
    assert s.moving_area == 900 + 600
    assert s.dominant_direction == pytest.approx(90.0, abs=1e-3)
    assert s.direction_share == pytest.approx(0.6, abs=1e-3)
    assert s.direction2 == pytest.approx(-90.0, abs=1e-3)
    assert s.speed_median == pytest.approx(3.0)
    # with sampling the area is still px² of the field
    assert FlowField(dx, dy).statistics(moving=mask, moving_step=2, sample=2).moving_area == 1500
    # below min_area nothing moves
    st = FlowField(dx, dy).statistics(moving=mask, moving_step=2, min_area=2000)
    assert math.isnan(st.dominant_direction) and st.speed_median == 0 and st.moving_area == 0
    d = st.to_dict()
    assert d["dominant_direction_deg"] is None and d["direction2_deg"] is None
    assert {"moving_area_px2", "direction_share", "direction2_share"} <= set(d)
    assert s.still().to_dict()["speed"] == 0.0


def test_statistics_takes_a_fitted_camera():
    from flowdir.field import CameraMotion

    f = block_field(bx=2.0, bg=(-1.0, 0.0))
    cam = CameraMotion(
        "affine", [[1, 0, -1.0], [0, 1, 0], [0, 0, 1]], -1.0, 0, 1, 180, 0, 1, 1, kind="pan"
    )
    s = f.statistics(camera=cam)
    assert s.camera is cam
    assert s.objects.dominant_direction == pytest.approx(0.0, abs=1e-3)
    assert s.objects.speed_median == pytest.approx(3.0, abs=1e-3)


def test_sorted_order_statistics_are_numpys():
    """The statistics' median and percentiles (one sort) give numpy's numbers exactly."""
    from flowdir.field import _median, _percentiles

    rng = np.random.default_rng(3)
    for n in [1, 2, 3, 4, 5, 10, 11, 99, 100, 4801, 19200]:
        for a in (
            rng.gamma(2.0, 3.0, n).astype(np.float32),
            np.round(rng.uniform(0, 5, n)).astype(np.float32),  # ties
        ):
            assert _percentiles(a) == tuple(float(v) for v in np.percentile(a, [10, 50, 90]))
            assert _median(a) == float(np.median(a))
    a = np.array([1.0, np.nan, 2.0], np.float32)
    assert all(math.isnan(v) for v in (*_percentiles(a), _median(a)))


def test_moving_mask_read_on_the_sample_grid():
    """A moving mask on a step grid read at every sample-th pixel (x, y) is cell
    (x // step, y // step), the last cell past the grid's end."""
    from flowdir.field import _moving_on

    rng = np.random.default_rng(4)
    for step, sample, (h, w) in [(2, 4, (480, 640)), (2, 4, (483, 641)), (2, 2, (50, 70)),
                                 (2, 3, (50, 70)), (4, 2, (61, 83)), (1, 4, (40, 41))]:  # fmt: skip
        m = rng.random((-(-h // step), -(-w // step))) > 0.5
        rows = [min(y // step, m.shape[0] - 1) for y in range(0, h, sample)]
        cols = [min(x // step, m.shape[1] - 1) for x in range(0, w, sample)]
        assert np.array_equal(_moving_on(m, step, (h, w), sample), m[np.ix_(rows, cols)])


def test_frame_and_regions_in_one_pass_equal_each_alone():
    """One read of the sample grid serves the frame and the regions: each scope's
    statistics are those of its own FlowField.statistics call."""
    from flowdir.field import _Sampled

    rng = np.random.default_rng(5)
    dx = rng.normal(1.5, 1.0, (96, 128)).astype(np.float32)
    dy = rng.normal(-0.5, 1.0, (96, 128)).astype(np.float32)
    f = FlowField(dx, dy, dt=0.04, valid=rng.random((96, 128)) > 0.1)
    moving = rng.random((48, 64)) > 0.4
    regions = [
        None,
        Region("a", rect=(10, 20, 50, 30)),
        Region("p", polygon=((5, 5), (90, 10), (40, 80))),
    ]
    for mov in (None, moving):
        grid = _Sampled(f, 3, moving=mov, moving_step=2)
        for r in regions:
            one = f.statistics(region=r, sample=3, moving=mov, moving_step=2, noise_floor=0.3)
            assert grid.statistics(region=r, noise_floor=0.3) == one
        assert grid.statistics() == f.statistics(sample=3, moving=mov, moving_step=2)


def test_from_array_planes_are_the_channels():
    rng = np.random.default_rng(6)
    for arr in (
        rng.normal(size=(37, 53, 2)).astype(np.float32),  # OpenCV's flow
        rng.normal(size=(37, 53, 2)),  # float64
        rng.normal(size=(53, 37, 2)).astype(np.float32).transpose(1, 0, 2),  # not contiguous
    ):
        f = FlowField.from_array(arr, dt=0.5)
        assert f.dx.dtype == np.float32 and f.dx.flags.c_contiguous and f.dy.flags.c_contiguous
        assert np.array_equal(f.dx, arr[..., 0].astype(np.float32))
        assert np.array_equal(f.dy, arr[..., 1].astype(np.float32))
        assert np.array_equal(f.to_array(), arr.astype(np.float32)) and f.dt == 0.5
