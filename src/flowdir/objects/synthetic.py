"""Synthetic multi-object clips with exact truth, H.264-encoded (compression noise is the point).

A still textured background (:class:`flowdir.evaluate.Texture`) with textured
rectangles and ellipses moving in straight lines at constant velocity, entering
and leaving the frame. Object k is drawn over objects before it. Truth per frame:
each object's id, visible box, centre and velocity; and the true crossings of
given :class:`~flowdir.objects.lines.CountingLine` s by the objects' centres.

Coordinates are px, image axes (y **down**); velocities px/frame in the scene,
px/s in the truth (``fps`` given). Directions use ``reference`` (right-ccw).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from .. import motion
from ..evaluate import Texture
from .lines import CountingLine

__all__ = ["ObjectScene", "SceneObject", "read_gray", "score", "write_clip"]


@dataclass(frozen=True)
class SceneObject:
    """A textured shape of size ``w`` × ``h`` px centred at (x0, y0) px at frame 0,
    moving (vx, vy) px/frame (y down)."""

    id: int
    shape: str  # "rect", "ellipse" or "car" (a smooth body, windows, a shadow)
    w: float
    h: float
    x0: float
    y0: float
    vx: float
    vy: float
    seed: int
    mean: float = 128.0

    def centre(self, k: float) -> tuple[float, float]:
        return self.x0 + self.vx * k, self.y0 + self.vy * k


@dataclass(frozen=True)
class ObjectScene:
    """A clip of ``n`` frames of ``size`` (H, W) at ``fps``, with ``objects``.

    Examples
    --------
    >>> s = ObjectScene.standard()
    >>> len(s.objects), s.frame(0).shape
    (4, (240, 320))
    """

    size: tuple[int, int]
    n: int
    fps: float
    objects: tuple[SceneObject, ...]
    seed: int = 0
    #: per-frame exposure gain (auto-exposure), None: 1 throughout
    gains: tuple[float, ...] | None = None
    #: the background's texture contrast (None: the default texture's)
    road_std: float | None = None

    @classmethod
    def standard(cls, *, n: int = 48, fps: float = 25.0, seed: int = 0) -> ObjectScene:
        """320×240: two rectangles passing side by side in opposite lanes (5 px/frame
        right, 7 px/frame left, 6 px apart), an ellipse going down-right (3, 1.5)
        and one coming up from the bottom edge (1.5 px/frame). Lines:
        :meth:`standard_lines`."""
        objs = (
            SceneObject(1, "rect", 40, 24, -10, 70, 5.0, 0.0, seed + 11, 80.0),
            SceneObject(2, "rect", 44, 24, 330, 100, -7.0, 0.0, seed + 12, 175.0),
            SceneObject(3, "ellipse", 36, 28, 40, 150, 3.0, 1.5, seed + 13, 90.0),
            SceneObject(4, "ellipse", 50, 30, 270, 262, 0.0, -1.5, seed + 14, 170.0),
        )
        return cls((240, 320), n, fps, objs, seed)

    @classmethod
    def cars(
        cls, *, n: int = 100, fps: float = 12.5, seed: int = 0, dip: float = 0.2
    ) -> ObjectScene:
        """640×360, overhead car park: three big low-texture cars (100–110 × 200–220 px,
        a smooth body with windows, a shadow) drive the lane, two up (a white one at 8
        px/frame, a dark red one at 6) and a grey one down (10 px/frame) passing the
        white one in the other lane, over a finely textured road. While the white car
        is in view the exposure dips by ``dip`` (auto-exposure). Lines:
        :meth:`cars_lines` (H: 2 up, 1 down)."""
        objs = (
            SceneObject(1, "car", 110, 220, 400, 490, 0.0, -8.0, seed + 21, 225.0),
            SceneObject(2, "car", 100, 200, 200, -320, 0.0, 10.0, seed + 22, 150.0),
            SceneObject(3, "car", 100, 210, 430, 655 + 6 * 40, 0.0, -6.0, seed + 23, 95.0),
        )
        k = np.arange(n, dtype=np.float64)
        # the white car is centred at frame (490 − 180) / 8 ≈ 39; in view ±30 frames
        gains = tuple(float(g) for g in 1.0 - dip * np.exp(-(((k - 39) / 14.0) ** 2)))
        return cls((360, 640), n, fps, objs, seed, gains, 10.0)

    @staticmethod
    def cars_lines() -> list[CountingLine]:
        """A horizontal line H at y = 180 across the frame."""
        return [CountingLine("H", 0, 180, 639, 180)]

    @staticmethod
    def standard_lines() -> list[CountingLine]:
        """A vertical line V at x = 200 (crossed by objects 1 →, 2 ←) and a horizontal
        line H at y = 200 (objects 3 ↓, 4 ↑)."""
        return [CountingLine("V", 200, 0, 200, 239), CountingLine("H", 0, 200, 319, 200)]

    def frame(self, k: int) -> NDArray[np.float32]:
        """Frame ``k`` as float32 gray (0..255)."""
        h, w = self.size
        img = _background(self.seed, self.size, self.road_std).astype(np.float64)
        for o in self.objects:
            cx, cy = o.centre(k)
            if o.shape == "car":  # its shadow first, down-right of the body
                _shadow(img, cx + 0.08 * o.w, cy + 0.05 * o.h, o.w, o.h)
            x0, x1 = (
                max(0, int(math.floor(cx - o.w / 2 - 1))),
                min(w, int(math.ceil(cx + o.w / 2 + 2))),
            )
            y0, y1 = (
                max(0, int(math.floor(cy - o.h / 2 - 1))),
                min(h, int(math.ceil(cy + o.h / 2 + 2))),
            )
            if x1 <= x0 or y1 <= y0:
                continue
            xs = np.arange(x0, x1, dtype=np.float64)[None, :]
            ys = np.arange(y0, y1, dtype=np.float64)[:, None]
            a, b = o.w / 2, o.h / 2
            if o.shape == "rect":
                alpha = np.clip(a + 0.5 - np.abs(xs - cx), 0, 1) * np.clip(
                    b + 0.5 - np.abs(ys - cy), 0, 1
                )
            elif o.shape == "car":  # a rounded rectangle
                r = 0.3 * a
                qx = np.maximum(np.abs(xs - cx) - (a - r), 0)
                qy = np.maximum(np.abs(ys - cy) - (b - r), 0)
                alpha = np.clip(r + 0.5 - np.hypot(qx, qy), 0, 1)
            else:
                r = np.hypot((xs - cx) / a, (ys - cy) / b)
                alpha = np.clip((1 - r) * min(a, b) + 0.5, 0, 1)
            if o.shape == "car":
                patch = _car_body(o, xs - cx, ys - cy)
            else:
                tex = Texture.random(o.seed, mean=o.mean, std=30.0, components=64)
                patch = tex.render((y1 - y0, x1 - x0), offset=(x0 - cx, y0 - cy))
            img[y0:y1, x0:x1] = img[y0:y1, x0:x1] * (1 - alpha) + patch * alpha
        if self.gains is not None:
            img *= self.gains[k]
        return img.astype(np.float32)

    def frames(self) -> list[NDArray[np.float32]]:
        return [self.frame(k) for k in range(self.n)]

    def times(self) -> list[float]:
        return [k / self.fps for k in range(self.n)]

    def truth(
        self, k: int, *, min_visible: float = 0.5, reference: str = "right-ccw"
    ) -> list[dict[str, Any]]:
        """Objects at frame ``k`` with at least ``min_visible`` of their box inside:
        ``id``, ``box`` (visible part, x, y, w, h px), ``centre`` (px), ``velocity``
        (px/s), ``speed`` (px/s), ``direction`` (deg, reference), ``visible`` (fraction)."""
        h, w = self.size
        out = []
        for o in self.objects:
            cx, cy = o.centre(k)
            bx0, bx1 = max(0.0, cx - o.w / 2), min(float(w), cx + o.w / 2)
            by0, by1 = max(0.0, cy - o.h / 2), min(float(h), cy + o.h / 2)
            vis = max(0.0, bx1 - bx0) * max(0.0, by1 - by0) / (o.w * o.h)
            if vis < min_visible:
                continue
            vx, vy = o.vx * self.fps, o.vy * self.fps
            out.append(
                {
                    "id": o.id,
                    "box": (bx0, by0, bx1 - bx0, by1 - by0),
                    "centre": (cx, cy),
                    "velocity": (vx, vy),
                    "speed": math.hypot(vx, vy),
                    "direction": float(motion.direction(vx, vy, reference=reference)),
                    "visible": vis,
                }
            )
        return out

    def crossings(
        self, lines: Sequence[CountingLine], *, reference: str = "right-ccw"
    ) -> list[dict[str, Any]]:
        """True crossings of the objects' centres during the clip: ``line``, ``id``,
        ``heading`` (0/1), ``heading_deg``, ``time`` (s)."""
        out = []
        end = self.n - 1
        for ln in lines:
            hd = ln.headings(reference=reference)
            nx, ny = ln.normal
            for o in self.objects:
                frac = ln.intersect(o.centre(0), o.centre(end))
                if frac is None:
                    continue
                heading = 0 if o.vx * nx + o.vy * ny > 0 else 1
                out.append(
                    {
                        "line": ln.name,
                        "id": o.id,
                        "heading": heading,
                        "heading_deg": hd[heading],
                        "time": frac * end / self.fps,
                    }
                )
        return out

    def write(self, path: str | Path, *, crf: int = 23) -> Path:
        """Render and encode the clip with libx264 at ``crf``."""
        return write_clip(path, self.frames(), self.times(), crf=crf)


def _shadow(img: NDArray[np.float64], cx: float, cy: float, w: float, h: float) -> None:
    """Darken a soft-edged box (a car's shadow) centred at (cx, cy) in place."""
    hh, ww = img.shape
    x0, x1 = max(0, int(cx - w / 2 - 4)), min(ww, int(cx + w / 2 + 5))
    y0, y1 = max(0, int(cy - h / 2 - 4)), min(hh, int(cy + h / 2 + 5))
    if x1 <= x0 or y1 <= y0:
        return
    xs = np.arange(x0, x1, dtype=np.float64)[None, :]
    ys = np.arange(y0, y1, dtype=np.float64)[:, None]
    soft = np.clip((w / 2 + 3 - np.abs(xs - cx)) / 6, 0, 1) * np.clip(
        (h / 2 + 3 - np.abs(ys - cy)) / 6, 0, 1
    )
    img[y0:y1, x0:x1] *= 1 - 0.45 * soft


def _car_body(o: SceneObject, u: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray:
    """A car seen from above at body coordinates (u across, v along, px from its
    centre): a smooth body (a faint shading, no texture) with a dark windscreen and
    rear window, a darker rim and a light roof line: a few edges, little else."""
    a, b = o.w / 2, o.h / 2
    front = -1.0 if o.vy < 0 or (o.vy == 0 and o.vx < 0) else 1.0  # windscreen ahead
    body = o.mean * (1 + 0.04 * (u / a) - 0.03 * (v / b)) + 0.0 * u
    t = v * front / b  # −1 rear … 1 front
    glass = (np.abs(u) < 0.78 * a) & (((t > 0.25) & (t < 0.5)) | ((t < -0.55) & (t > -0.75)))
    body = np.where(glass, 45.0 + 0.1 * o.mean, body)
    rim = (np.abs(u) > 0.9 * a) | (np.abs(v) > 0.94 * b)
    body = np.where(rim & ~glass, 0.7 * o.mean, body)
    line = np.abs(np.abs(u) - 0.55 * a) < 1.0
    body = np.where(line & (np.abs(t) < 0.2), 0.85 * o.mean, body)
    return body


@functools.lru_cache(maxsize=4)
def _background(seed: int, size: tuple[int, int], std: float | None = None) -> NDArray[np.float32]:
    tex = Texture.random(seed) if std is None else Texture.random(seed, mean=90.0, std=std)
    img = tex.render(size)
    img.flags.writeable = False
    return img


def write_clip(
    path: str | Path, frames: Sequence[np.ndarray], times: Sequence[float], *, crf: int = 23
) -> Path:
    """Encode gray frames (float or uint8, 0..255) at presentation times (s) with
    libx264 (yuv420p, preset veryfast) at quality ``crf`` (0 lossless … 51)."""
    h, w = frames[0].shape
    tb = Fraction(1, 1000)
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=30)
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        s.codec_context.time_base = s.time_base = tb
        s.options = {"crf": str(int(crf)), "preset": "veryfast"}
        for img, t in zip(frames, times, strict=True):
            g = np.clip(np.round(img), 0, 255).astype(np.uint8)
            f = av.VideoFrame.from_ndarray(np.dstack([g, g, g]), format="rgb24")
            f.pts, f.time_base = int(round(t * 1000)), tb
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return Path(path)


def read_gray(path: str | Path) -> tuple[list[NDArray[np.uint8]], list[float]]:
    """Decode a clip to uint8 gray frames and their times (s)."""
    frames, times = [], []
    with av.open(str(path)) as c:
        for f in c.decode(video=0):
            frames.append(f.to_ndarray(format="gray"))
            times.append(float(f.time))
    return frames, times


def score(
    scene: ObjectScene,
    detections: Sequence[Sequence[Any]],
    tracked: Sequence[Sequence[Any]],
    counts: dict[str, tuple[int, int]],
    lines: Sequence[CountingLine],
    *,
    min_visible: float = 0.9,
    reference: str = "right-ccw",
) -> dict[str, Any]:
    """Score a run against the truth.

    Parameters
    ----------
    detections : per pair k (frames k → k+1), the MovingObject s found.
    tracked : per pair, the confirmed Track s matched in that pair.
    counts : line name → (heading 0, heading 1) counts.
    min_visible : only objects at least this much inside the frame are scored.

    Returns
    -------
    dict with ``direction_err`` (per object id: median over pairs of the detection's
    |error|, deg), ``speed_err`` (per id: median relative error), ``track_direction_err``
    and ``track_speed_err`` (per id: error of its main track's flow direction and
    median speed), ``missed`` (object-pairs with no detection),
    ``object_pairs``, ``id_switches``, ``switches_per_100``, ``counts_exact`` (bool)
    and ``counts``/``true_counts``.
    """
    dir_err: dict[int, list[float]] = {}
    spd_err: dict[int, list[float]] = {}
    last_id: dict[int, int] = {}
    votes: dict[int, dict[int, Any]] = {}  # truth id → track id → (hits, track)
    switches = missed = pairs = 0
    for k, (dets, trs) in enumerate(zip(detections, tracked, strict=True)):
        truth = scene.truth(k, min_visible=min_visible, reference=reference)
        pairs += len(truth)
        for tj, d in _match(truth, [o.centroid for o in dets]):
            if d is None:
                missed += 1
                continue
            o = dets[d]
            dir_err.setdefault(tj["id"], []).append(
                abs(float(motion.angle_difference(o.direction, tj["direction"])))
            )
            spd_err.setdefault(tj["id"], []).append(abs(o.speed / tj["speed"] - 1))
        for tj, d in _match(truth, [t.position for t in trs]):
            if d is None:
                continue
            tid = trs[d].id
            v = votes.setdefault(tj["id"], {}).setdefault(tid, [0, trs[d]])
            v[0] += 1
            if tj["id"] in last_id and last_id[tj["id"]] != tid:
                switches += 1
            last_id[tj["id"]] = tid
    by_id = {o.id: o for o in scene.objects}
    track_dir, track_speed = {}, {}
    for i, v in sorted(votes.items()):
        tr = max(v.values(), key=lambda x: x[0])[1]
        o = by_id[i]
        true_dir = float(motion.direction(o.vx, o.vy, reference=reference))
        track_dir[i] = abs(float(motion.angle_difference(tr.flow_direction, true_dir)))
        track_speed[i] = abs(tr.speed / (math.hypot(o.vx, o.vy) * scene.fps) - 1)
    true = {ln.name: [0, 0] for ln in lines}
    for c in scene.crossings(lines, reference=reference):
        true[c["line"]][c["heading"]] += 1
    got = {ln.name: list(counts.get(ln.name, (0, 0))) for ln in lines}
    return {
        "direction_err": {i: float(np.median(v)) for i, v in sorted(dir_err.items())},
        "speed_err": {i: float(np.median(v)) for i, v in sorted(spd_err.items())},
        "track_direction_err": track_dir,
        "track_speed_err": track_speed,
        "missed": missed,
        "object_pairs": pairs,
        "id_switches": switches,
        "switches_per_100": 100.0 * switches / max(pairs, 1),
        "counts": got,
        "true_counts": true,
        "counts_exact": got == true,
    }


def _match(
    truth: list[dict[str, Any]], points: list[tuple[float, float]]
) -> list[tuple[dict[str, Any], int | None]]:
    """Truth objects matched to points (centroids) within half their box size."""
    if not truth:
        return []
    if not points:
        return [(t, None) for t in truth]
    cost = np.array(
        [[math.hypot(p[0] - t["centre"][0], p[1] - t["centre"][1]) for p in points] for t in truth]
    )
    rows, cols = linear_sum_assignment(cost)
    got = {
        r: c
        for r, c in zip(rows, cols, strict=True)
        if cost[r, c] <= 0.5 * max(truth[r]["box"][2], truth[r]["box"][3])
    }
    return [(t, got.get(i)) for i, t in enumerate(truth)]
