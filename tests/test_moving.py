"""flowdir.moving: a pixel moves only when the frames say so (synthetic truths, H.264)."""

from __future__ import annotations

import itertools

import av
import cv2
import numpy as np
import pytest
from _clips import write_clip

from flowdir.estimators import estimate
from flowdir.evaluate import Texture, fourier_shift, texture
from flowdir.field import CameraMotion, FlowField
from flowdir.motion import FlowdirError
from flowdir.moving import MIN_NOISE, Persistence, frame_noise, motion_mask

SHAPE = (120, 160)
STILL_SHARE = 0.002  # a "still" pair: fewer than 0.2 % of cells move


def decoded(path):
    with av.open(str(path)) as c:
        return [f.to_ndarray(format="gray") for f in c.decode(video=0)]


def u8(img):
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def shares(frames, **kw):
    out = []
    for a, b in itertools.pairwise(frames):
        out.append(motion_mask(a, b, estimate(a, b, method="fast"), **kw).share)
    return np.array(out)


def test_identical_frames_nothing_moves():
    a = u8(texture(SHAPE, seed=4))
    rng = np.random.default_rng(0)
    junk = FlowField(rng.normal(0, 3, SHAPE), rng.normal(0, 3, SHAPE))  # flow says "moves"
    for flow in (estimate(a, a, method="fast"), junk):
        ev = motion_mask(a, a, flow)
        assert not ev.mask.any()
        assert ev.share == 0.0 and ev.area == 0.0
        assert ev.noise == MIN_NOISE


@pytest.mark.parametrize("crf", [18, 23, 28, 35])
def test_h264_still_scene_is_still(tmp_path, crf):
    rng = np.random.default_rng(crf)
    bg = texture(SHAPE, seed=crf)
    frames = [bg + rng.normal(0, 2.0, SHAPE) for _ in range(15)]
    dec = decoded(write_clip(tmp_path / "still.mp4", frames, [k / 25 for k in range(15)], crf=crf))
    s = shares(dec)
    assert np.mean(s < STILL_SHARE) >= 0.98, s


def test_gain_change_is_not_motion():
    rng = np.random.default_rng(1)
    a = texture(SHAPE, seed=5)
    f0 = u8(a + rng.normal(0, 1.0, SHAPE))
    for g, o in [(0.8, 0.0), (1.2, -20.0), (1.0, 15.0)]:
        f1 = u8(g * a + o + rng.normal(0, 1.0, SHAPE))
        ev = motion_mask(f0, f1, estimate(f0, f1, method="fast"))
        assert ev.share < STILL_SHARE, (g, o, ev.share)
        assert abs(ev.gain - g) < 0.03


def _object_clip(tmp_path, crf=23, v=(3.0, 0.0), n=8, size=40):
    h, w = SHAPE
    bg = Texture.random(7, std=30.0)
    fg = Texture.random(8, mean=150.0, std=40.0)
    yy, xx = np.mgrid[0:h, 0:w]
    rng = np.random.default_rng(2)
    frames, boxes = [], []
    for k in range(n):
        cx, cy = 50 + v[0] * k, 60 + v[1] * k
        box = (np.abs(xx - cx) < size / 2) & (np.abs(yy - cy) < size / 2)
        img = np.where(box, fg.render(SHAPE, offset=(-v[0] * k, -v[1] * k)), bg.render(SHAPE))
        frames.append(img + rng.normal(0, 1.5, SHAPE))
        boxes.append(box)
    dec = decoded(write_clip(tmp_path / "obj.mp4", frames, [k / 25 for k in range(n)], crf=crf))
    return dec, boxes


def _dilate(m, r):
    import cv2

    return cv2.dilate(m.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)).astype(bool)


def test_moving_object_moves_background_does_not(tmp_path):
    dec, boxes = _object_clip(tmp_path)
    gate = Persistence(pairs=2)
    for k in range(len(dec) - 1):
        a, b = dec[k], dec[k + 1]
        ev = motion_mask(a, b, estimate(a, b, method="fast"))
        kept = gate.update(ev)
        full = ev.full_mask(SHAPE)
        obj = boxes[k]
        assert full[obj].mean() >= 0.90, (k, full[obj].mean())
        # The background away from the object (the box averages residuals over 10 px,
        # and the strip the object covers next is occluded, not explained):
        far = ~_dilate(obj, 10)
        assert full[far].mean() <= 0.01, (k, full[far].mean())
        if k >= 1:
            assert gate.moving and kept.any()


def test_object_below_noise_is_not_found_when_frames_do_not_change():
    # A flat (textureless) object carries no evidence of its motion: the frames do not
    # change inside it, so it must not be claimed, whatever the flow says.
    a = u8(np.full(SHAPE, 100.0))
    flow = FlowField(np.full(SHAPE, 3.0), np.zeros(SHAPE))
    assert not motion_mask(a, a.copy(), flow).mask.any()


def test_whole_frame_pan_everything_moves_unless_it_is_the_camera():
    a = texture(SHAPE, seed=9)
    rng = np.random.default_rng(3)
    f0 = u8(a + rng.normal(0, 1.0, SHAPE))
    f1 = u8(fourier_shift(a, -2.0, 1.0) + rng.normal(0, 1.0, SHAPE))
    flow = estimate(f0, f1, method="fast")
    assert motion_mask(f0, f1, flow).share >= 0.9
    assert motion_mask(f0, f1, flow, camera="translation").share < STILL_SHARE
    assert motion_mask(f0, f1, flow, camera=(-2.0, 1.0)).share < STILL_SHARE
    cam = CameraMotion("affine", [[1, 0, -2.0], [0, 1, 1.0], [0, 0, 1]], -2.0, 1.0, 2.2, 0, 0, 1, 1)
    assert motion_mask(f0, f1, flow, camera=cam).share < STILL_SHARE
    # and a wrong camera model leaves the motion relative to it
    assert motion_mask(f0, f1, flow, camera=(2.0, 0.0)).share >= 0.5


def test_subpixel_drift_is_camera_motion(tmp_path):
    tex = Texture.random(11, std=35.0)
    rng = np.random.default_rng(4)
    frames = [
        tex.render(SHAPE, offset=(0.3 * k, 0.1 * k)) + rng.normal(0, 1.5, SHAPE) for k in range(8)
    ]
    dec = decoded(write_clip(tmp_path / "drift.mp4", frames, [k / 25 for k in range(8)], crf=23))
    assert np.all(shares(dec, camera="translation") < STILL_SHARE)


def test_frame_noise_recovers_gaussian_sigma():
    rng = np.random.default_rng(5)
    a = rng.normal(128, 20, (240, 320))
    for s in (2.0, 4.0, 8.0):
        b = 0.9 * a + 5 + rng.normal(0, s, a.shape)  # gain and offset do not count
        est = frame_noise(a, b, step=1)
        assert abs(est - s) < 0.1 * s, (s, est)
    assert frame_noise(a, a) == MIN_NOISE


def test_frame_noise_ignores_a_moving_minority():
    rng = np.random.default_rng(6)
    a = rng.normal(128, 20, (240, 320))
    b = a + rng.normal(0, 3.0, a.shape)
    b[:40, :80] = rng.normal(128, 20, (40, 80))  # 4 % of the frame changes wholesale
    assert abs(frame_noise(a, b, step=1) - 3.0) < 0.5


def test_persistence_drops_flicker_keeps_motion():
    class Ev:
        def __init__(self, m):
            self.mask, self.step, self.noise = m, 2, 1.0

    rng = np.random.default_rng(7)
    gate = Persistence(pairs=2, reach=2, min_area=100)
    for _ in range(50):  # random isolated blips, never twice near one place
        m = np.zeros((60, 80), bool)
        m[rng.integers(0, 60, 3), rng.integers(0, 80, 3)] = True
        gate.update(Ev(_dilate(m, 1)))
        # blips may land near last pair's by chance, but never add up to an object
        assert not gate.moving
    obj = np.zeros((60, 80), bool)
    obj[20:30, 10:20] = True
    gate.reset()
    assert not gate.update(Ev(obj)).any()
    for k in range(1, 5):
        gate.update(Ev(np.roll(obj, 2 * k, axis=1)))
        assert gate.moving and gate.area >= 100


def test_bad_inputs_raise():
    a = u8(texture(SHAPE, seed=1))
    flow = estimate(a, a, method="fast")
    with pytest.raises(FlowdirError):
        motion_mask(a, a[:, :100], flow)
    with pytest.raises(FlowdirError):
        motion_mask(a, a, flow, step=3)
    with pytest.raises(FlowdirError):
        motion_mask(a, a, flow, camera="zoom")
    with pytest.raises(FlowdirError):
        motion_mask(a, a, np.zeros((10, 10, 2)))


def test_reduced_frames_are_reused_but_never_stale():
    # a frame is the second of one pair and the first of the next: a read-only frame
    # (as the video sources hand on) is reduced once; a writeable one may change, so
    # it is reduced afresh, never stale
    from flowdir.moving import _down, _reduced

    rng = np.random.default_rng(5)
    buf = rng.integers(0, 255, (96, 128), dtype=np.uint8)
    first = _reduced(buf, 2)
    buf[40:50, 60:70] = 255 - buf[40:50, 60:70]  # refilled in place
    again = _reduced(buf, 2)
    np.testing.assert_array_equal(again, _down(buf, 2))
    assert not np.array_equal(again, first)
    buf.flags.writeable = False
    kept = _reduced(buf, 2)
    assert _reduced(buf, 2) is kept and not kept.flags.writeable
    np.testing.assert_array_equal(kept, cv2.pyrDown(buf).astype(np.float32))


def _dense_reference(f0, f1, fx, fy, null, gain, offset, window=5):
    """The evidence as one full-grid pass computes it (the definition in the module
    docstring), for a fixed camera or a translation null (cells): mask before growth."""
    h, w = f0.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    tx, ty = null
    warped = cv2.remap(f1, xx + fx, yy + fy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    ref = f0 * np.float32(gain) + np.float32(offset)
    r_flow = cv2.blur(np.abs(warped - ref), (window, window))
    ux, uy = fx - np.float32(tx), fy - np.float32(ty)
    return r_flow, ux * ux + uy * uy


def test_evidence_in_the_changed_box_equals_a_full_grid_pass():
    # the flow's warp and residual are made only around the cells that changed: there
    # they must be the full grid's values, and no cell outside that box may move
    from flowdir.moving import _reduced

    h, w = 120, 160
    tex = texture((h, w), seed=7)
    frames = []
    for k in range(3):
        img = tex.copy()
        img[40:80, 30 + 3 * k : 70 + 3 * k] = texture((40, 40), seed=8)
        frames.append(u8(img))
    a, b = frames[0], frames[1]
    flow = estimate(a, b, method="fast")
    ev = motion_mask(a, b, flow, grow=0)
    assert ev.mask.any()
    f0, f1 = _reduced(a, 2), _reduced(b, 2)
    fx = np.ascontiguousarray(flow.dx[::2, ::2]) / 2
    fy = np.ascontiguousarray(flow.dy[::2, ::2]) / 2
    r_flow, u2 = _dense_reference(f0, f1, fx, fy, (0.0, 0.0), ev.gain, ev.offset)
    done = np.isfinite(ev.flow_residual)
    assert done.any() and done[ev.mask].all()
    np.testing.assert_allclose(ev.flow_residual[done], r_flow[done], atol=1e-4)
    t = 2.0 * ev.noise
    want = (ev.null_residual - r_flow > t) & (r_flow < 0.5 * ev.null_residual) & (u2 > 0.125**2)
    assert np.count_nonzero(want != ev.mask) <= 2  # float ties at the thresholds at most
    assert not (ev.null_residual[~done] > t).any()  # outside the box nothing changed


def _small_mover_clip(tmp_path, w, h, crf, velocity, *, textured):
    """One ``w`` × ``h`` px textured object moving ``velocity`` px per frame over the
    default texture (or a faint one, σ 8 gray levels), 320 × 240, 20 frames, H.264 at
    ``crf``: 16 × 12 a bright rectangle, 24 × 16 an ellipse of mean gray 175 (less
    contrast with the background, object 2's of ObjectScene.standard)."""
    from flowdir.objects.synthetic import ObjectScene, SceneObject, read_gray

    vx, vy = velocity
    shape, mean = ("rect", 200.0) if w == 16 else ("ellipse", 175.0)
    obj = SceneObject(1, shape, w, h, 160 - 10 * vx, 120 - 10 * vy, vx, vy, 13, mean)
    scene = ObjectScene((240, 320), 20, 25.0, (obj,), road_std=None if textured else 8.0)
    frames, _ = read_gray(scene.write(tmp_path / f"small{w}x{h}_{crf}.mp4", crf=crf))
    return scene, frames


@pytest.mark.parametrize("textured", [True, False], ids=["texture", "faint"])
@pytest.mark.parametrize("crf", [23, 35])
@pytest.mark.parametrize("size", [(16, 12), (24, 16)], ids=["16x12", "24x16"])
def test_small_object_is_confirmed_moving(tmp_path, size, crf, textured):
    # objects of about two DIS patches: the dense flow smears them, the blob's own
    # displacement must confirm them (kept over two pairs) on most pairs, and the
    # flow there must point the object's way
    from flowdir.moving import scene_motion

    w, h = size
    velocity = (3.0, 0.0) if w == 16 else (0.0, -3.0)  # right; up (y down)
    scene, frames = _small_mover_clip(tmp_path, w, h, crf, velocity, textured=textured)
    gate = Persistence(min_area=100)
    found, angles = 0, []
    for k, (a, b) in enumerate(itertools.pairwise(frames)):
        flow = estimate(a, b, method="fast")
        kept = gate.update(scene_motion(a, b, flow).evidence)
        cx, cy = scene.objects[0].centre(k)
        inside = np.zeros_like(kept)
        inside[
            int(cy - h / 2) // 2 : int(cy + h / 2) // 2, int(cx - w / 2) // 2 : int(cx + w / 2) // 2
        ] = True
        stray = kept & ~cv2.dilate(inside.view(np.uint8), np.ones((17, 17), np.uint8)).astype(bool)
        assert not stray.any(), (k, np.argwhere(stray)[:5], (cx / 2, cy / 2))
        if np.count_nonzero(kept & inside) >= 0.3 * inside.sum():
            found += 1
            sel = kept & inside
            fx = np.median(flow.dx[::2, ::2][sel])
            fy = np.median(flow.dy[::2, ::2][sel])
            angles.append(np.degrees(np.arctan2(fy, fx)))
    truth = np.degrees(np.arctan2(velocity[1], velocity[0]))
    assert found >= 0.6 * (len(frames) - 2), found
    err = np.abs((np.array(angles) - truth + 180) % 360 - 180)
    assert np.median(err) <= 20, err


def test_compression_noise_alone_moves_nothing_crf35(tmp_path):
    # a still textured scene with sensor noise, H.264 at CRF 35: the blobs that its
    # re-coded blocks change must not be confirmed by any local displacement
    from flowdir.moving import scene_motion

    rng = np.random.default_rng(35)
    bg = Texture.random(3).render((240, 320))
    frames = [bg + rng.normal(0, 3.0, bg.shape) for _ in range(20)]
    dec = decoded(write_clip(tmp_path / "noise35.mp4", frames, [k / 25 for k in range(20)], crf=35))
    gate = Persistence(min_area=100)
    for a, b in itertools.pairwise(dec):
        ev = scene_motion(a, b, estimate(a, b, method="fast")).evidence
        assert np.count_nonzero(ev.mask) <= 4, np.count_nonzero(ev.mask)
        gate.update(ev)
        assert not gate.moving
