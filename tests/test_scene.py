"""flowdir.moving.scene_motion: the camera's motion is the background's (H.264 synthetic truths)."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest
from _clips import write_clip

from flowdir.estimators import estimate
from flowdir.evaluate import Texture
from flowdir.moving import Persistence, scene_motion
from flowdir.objects.synthetic import read_gray

SHAPE = (144, 192)
N = 8


def scenes(tmp_path, name, frames):
    path = write_clip(
        tmp_path / f"{name}.mp4", frames, [k / 25 for k in range(len(frames))], crf=23
    )
    dec, _ = read_gray(path)
    out = []
    for a, b in itertools.pairwise(dec):
        out.append(scene_motion(a, b, estimate(a, b, method="fast", dt=0.04)))
    return out


def composite(k, *, bg_v=(0.0, 0.0), obj_v=(2.0, 0.0), box=None, seed=0):
    """A background moving bg_v px/frame and a textured box moving obj_v px/frame."""
    _h, _w = SHAPE
    bg = Texture.random(seed, std=35.0).render(SHAPE, offset=(-bg_v[0] * k, -bg_v[1] * k))
    if box is None:
        return bg
    x0, y0, bw, bh = box
    fg = Texture.random(seed + 7, mean=140.0, std=40.0).render(
        SHAPE, offset=(-obj_v[0] * k, -obj_v[1] * k)
    )
    m = np.zeros(SHAPE, bool)
    xs, ys = int(round(x0 + obj_v[0] * k)), int(round(y0 + obj_v[1] * k))
    m[max(ys, 0) : ys + bh, max(xs, 0) : xs + bw] = True
    return np.where(m, fg, bg)


def test_large_object_on_a_fixed_camera_is_not_a_pan(tmp_path):
    # a box covering 60 % of the frame moving 2 px/frame right; the rest is still
    h, w = SHAPE
    bw, bh = int(0.75 * w), int(0.8 * h)  # 0.6 of the area
    frames = [composite(k, obj_v=(2.0, 0.0), box=(4, (h - bh) // 2, bw, bh)) for k in range(N)]
    out = scenes(tmp_path, "big", frames)
    kinds = [s.camera.kind for s in out]
    assert kinds.count("still") >= len(out) - 1, kinds
    # the object moves (a good part of its cells), the camera null is ~zero
    assert np.median([s.evidence.share for s in out]) > 0.25
    assert all(abs(s.camera.dx) < 0.5 and abs(s.camera.dy) < 0.5 for s in out)


def test_whole_frame_pan_is_a_pan_and_only_the_other_mover_moves(tmp_path):
    _h, _w = SHAPE
    box = (60, 50, 40, 40)
    frames = [composite(k, bg_v=(-3.0, 0.0), obj_v=(0.0, 2.0), box=box) for k in range(N)]
    out = scenes(tmp_path, "pan", frames)
    kinds = [s.camera.kind for s in out]
    assert kinds.count("pan") >= len(out) - 1, kinds
    assert np.median([s.camera.dx for s in out]) == pytest.approx(-3.0, abs=0.3)
    # relative to the pan, only the box moves: well under the box's share of the frame x 2
    gate = Persistence(min_area=100)
    for s in out:
        gate.update(s.evidence)
    ev = out[-1].evidence
    inside = np.zeros(ev.mask.shape, bool)
    y0 = (50 + 2 * (N - 2)) // ev.step
    inside[max(y0 - 8, 0) : y0 + 40 // ev.step + 8, 60 // ev.step - 8 : 100 // ev.step + 8] = True
    assert ev.mask[inside].mean() > 0.3
    assert ev.mask[~inside].mean() < 0.05


def test_zoom_is_forward_not_a_pan(tmp_path):
    h, w = SHAPE
    big = Texture.random(3, std=35.0).render((h * 2, w * 2))
    frames = []
    for k in range(N):
        s = 1.02**k
        m = np.array([[s, 0, (w - 1) / 2 - s * (w - 1)], [0, s, (h - 1) / 2 - s * (h - 1)]])
        # the big texture's centre at the frame centre, scaled by s about it
        frames.append(cv2.warpAffine(big.astype(np.float32), m, (w, h), flags=cv2.INTER_LINEAR))
    out = scenes(tmp_path, "zoom", frames)
    kinds = [s.camera.kind for s in out]
    assert kinds.count("forward") >= len(out) - 1, kinds
    assert "pan" not in kinds


def test_half_still_half_moving_is_ambiguous(tmp_path):
    _h, w = SHAPE
    # the left half still, the right half a texture sliding right: which is the camera?
    frames = []
    for k in range(N):
        left = Texture.random(1, std=35.0).render(SHAPE)
        right = Texture.random(2, std=35.0).render(SHAPE, offset=(-3.0 * k, 0.0))
        img = left.copy()
        img[:, w // 2 :] = right[:, w // 2 :]
        frames.append(img)
    out = scenes(tmp_path, "half", frames)
    amb = [s.camera.ambiguous for s in out]
    assert sum(amb) >= len(out) - 1, [(s.camera.kind, s.still_share) for s in out]


def test_no_camera_model_keeps_camera_none_and_still_scene_still():
    a = Texture.random(5, std=30.0).render(SHAPE).astype(np.float32)
    sm = scene_motion(a, a, estimate(a, a, method="fast"), camera=None)
    assert sm.camera is None and not sm.evidence.mask.any()


def test_still_share_is_the_share_of_textured_cells_whose_flow_is_near_zero():
    # the decision samples every 2nd cell each way: its share must be the full grid's
    # (the definition: textured cells, gradient >= 3 gray levels per cell at half
    # resolution, whose flow is under still_flow px per pair) within sampling error
    box = (20, 30, 90, 70)  # 90 × 70 px of 192 × 144: about a fifth of the frame moves
    a = composite(0, obj_v=(4.0, 0.0), box=box)
    b = composite(1, obj_v=(4.0, 0.0), box=box)
    a8, b8 = (np.clip(np.round(x), 0, 255).astype(np.uint8) for x in (a, b))
    flow = estimate(a8, b8, method="fast")
    sm = scene_motion(a8, b8, flow)
    f0 = cv2.pyrDown(a8).astype(np.float32)
    gx = np.zeros_like(f0)
    gy = np.zeros_like(f0)
    gx[:, 1:-1] = (f0[:, 2:] - f0[:, :-2]) / 2
    gy[1:-1] = (f0[2:] - f0[:-2]) / 2
    textured = gx**2 + gy**2 >= 9
    fx, fy = flow.dx[::2, ::2] / 2, flow.dy[::2, ::2] / 2
    near = (fx**2 + fy**2 < 0.5**2) & textured
    dense = near.sum() / textured.sum()
    assert 0.6 < dense < 0.95
    assert sm.still_share == pytest.approx(dense, abs=0.02)
