"""A moving camera's rows: the objects' motion is what moves against the background.

Truth: rendered pans (a texture moving exactly, with and without a box moving its own
way), H.264-compressed like real footage. On a pure pan nothing moves relative to the
scene; the affine fit's own error (DIS's smoothing, the codec) is above the flow's
noise floor on most of the frame, so the objects' statistics must come from the
motion the frames confirm against the camera null, not from the flow's departure from
the fit.
"""

from __future__ import annotations

import math
import statistics

import numpy as np
from _clips import write_clip

from flowdir import motion
from flowdir.evaluate import Texture
from flowdir.video import analyze_video

SHAPE = (144, 192)
N = 14
BG = (-3.0, 0.0)


def _frames(box_v=None):
    out = []
    for k in range(N):
        bg = Texture.random(3, std=35.0).render(SHAPE, offset=(-BG[0] * k, -BG[1] * k))
        if box_v is not None:
            fg = Texture.random(10, mean=140.0, std=40.0).render(
                SHAPE, offset=(-box_v[0] * k, -box_v[1] * k)
            )
            m = np.zeros(SHAPE, bool)
            x, y = int(round(70 + box_v[0] * k)), int(round(40 + box_v[1] * k))
            m[y : y + 44, x : x + 44] = True
            bg = np.where(m, fg, bg)
        out.append(bg)
    return out


def _frame_rows(path):
    res = analyze_video(path, method="fast", camera="affine")
    rows = [r for r in res.rows if r["scope"] == "frame"]
    assert rows and all(r["camera_kind"] == "pan" for r in rows[1:]), [
        r["camera_kind"] for r in rows
    ]
    return rows


def test_a_pure_pan_has_no_object_motion(tmp_path):
    path = write_clip(tmp_path / "pan.mp4", _frames(), [k / 25 for k in range(N)], crf=23)
    rows = _frame_rows(path)
    # the screen moves: the camera's direction is the pan's (180°, 75 px/s)
    cams = [r["camera_direction_deg"] for r in rows]
    assert all(abs(float(motion.angle_difference(d, 180.0))) < 2.0 for d in cams), cams
    fracs = [r["object_moving_fraction"] for r in rows]
    assert max(fracs) < 0.02, fracs
    assert sum(r["object_direction_deg"] is not None for r in rows) <= 1


def test_a_box_moving_against_the_pan_gives_its_relative_motion(tmp_path):
    box_v = (0.0, 2.0)  # on screen: down 2 px/frame while the scene moves left 3
    path = write_clip(tmp_path / "box.mp4", _frames(box_v), [k / 25 for k in range(N)], crf=23)
    rows = _frame_rows(path)[2:]  # the first pairs: persistence has not confirmed it yet
    rel = (box_v[0] - BG[0], box_v[1] - BG[1])
    true_dir = float(motion.direction(*rel))
    true_speed = math.hypot(*rel) * 25
    dirs = [r["object_direction_deg"] for r in rows if r["object_direction_deg"] is not None]
    assert len(dirs) >= len(rows) - 1
    err = [abs(float(motion.angle_difference(d, true_dir))) for d in dirs]
    assert statistics.median(err) < 3.0, err
    # the median over the confirmed cells, which include the box's rim, where DIS (8 px
    # patches at half resolution) blurs the flow: low by about a quarter on a 44 px box
    # (the per-object rows measure an object's own speed); noise read as motion
    # (the fit's error over the whole frame) gave 2 % of it
    speeds = [r["object_speed"] for r in rows if r["object_direction_deg"] is not None]
    assert 0.65 < statistics.median(speeds) / true_speed < 1.05, speeds
    # the box is 44 × 44 of 144 × 192: its share, not the fit's noise over the frame
    assert statistics.median(r["object_moving_fraction"] for r in rows) < 0.2
