"""Drawing over video frames: tracked objects, counting lines, the compass dial.

What :func:`flowdir.viz.annotate_frame` draws besides the flow's arrows, in place on
RGB ``uint8`` frames, with OpenCV. What stays the same from frame to frame (the dial,
the lines with their heading arrows) is drawn once into a cached layer, which each
frame blends on its own pixels only. Positions are px, image axes (y down); every
angle comes from :mod:`flowdir.motion` (and a line's headings from the line).
"""

from __future__ import annotations

import functools
import math
import zlib
from collections.abc import Callable, Mapping
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from . import motion
from .field import FlowStats

__all__ = ["LINE_COLOR", "draw_lines", "draw_tracks", "track_color"]

RGB = NDArray[np.uint8]

_TILE = 16  # px: a layer is blended in tiles this size

_HALF = math.sqrt(0.5)  # cos 45° = sin 45°: arrow heads are cv2.arrowedLine's, ±45° back
_SHIFT = 4  # polylines with 4 fractional bits: sub-pixel ends, smooth anti-aliasing


def _arrow_polylines(
    x0: NDArray, y0: NDArray, x1: NDArray, y1: NDArray, tip: float = 0.3
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """Shafts (N, 2, 2) and heads (N, 3, 2) of arrows (x0, y0) → (x1, y1) as fixed-point
    points for :func:`cv2.polylines` (``shift=_SHIFT``): one call draws them all."""
    bx, by = (x0 - x1) * tip, (y0 - y1) * tip  # the way back from the tip, tip × long
    end = np.stack([x1, y1], -1)
    w1 = np.stack([x1 + _HALF * (bx - by), y1 + _HALF * (bx + by)], -1)
    w2 = np.stack([x1 + _HALF * (bx + by), y1 + _HALF * (by - bx)], -1)
    f = float(1 << _SHIFT)
    shafts = np.rint(np.stack([np.stack([x0, y0], -1), end], 1) * f).astype(np.int32)
    heads = np.rint(np.stack([w1, end, w2], 1) * f).astype(np.int32)
    return shafts, heads


def _polyarrows(
    img: RGB, shafts: NDArray[np.int32], heads: NDArray[np.int32], color: Any, thickness: int
) -> None:
    # the (N, k, 2) arrays as they are: OpenCV reads each row as a polyline
    cv2.polylines(img, shafts, False, color, thickness, cv2.LINE_AA, _SHIFT)
    cv2.polylines(img, heads, False, color, thickness, cv2.LINE_AA, _SHIFT)


#: Colour (RGB) of counting lines and their heading arrows.
LINE_COLOR = (255, 214, 0)
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def track_color(track_id: Any) -> tuple[int, int, int]:
    """A colour (RGB) of its own for each track id, the same in every frame and every run.

    Whole-number ids step round the hue circle by the golden ratio, so that consecutive
    ids are far apart; any other id hashes (CRC-32) to a hue.
    """
    import colorsys

    if isinstance(track_id, int | np.integer):
        hue = (int(track_id) * 0.6180339887498949) % 1.0
    else:
        hue = zlib.crc32(str(track_id).encode()) / 2**32
    r, g, b = colorsys.hsv_to_rgb(hue, 0.8, 1.0)
    return int(r * 255), int(g * 255), int(b * 255)


class _Layer:
    """What stays the same from frame to frame (the compass dial, counting lines), drawn
    once: premultiplied colour and alpha on the pixels it covers, blended onto each frame."""

    def __init__(self, h: int, w: int) -> None:
        self._p: NDArray[np.float32] | None = np.zeros((h, w, 3), np.float32)
        self._a = np.zeros((h, w), np.float32)
        self.labels: list[tuple[str, int, float, tuple[float, float], tuple[float, float]]] = []

    def add(self, color: tuple[int, int, int], alpha: float, draw: Callable[..., Any]) -> None:
        """Composite ``draw(mask, 255)`` in ``color`` at ``alpha`` over what is there."""
        assert self._p is not None
        m = np.zeros(self._a.shape, np.uint8)
        draw(m, 255)
        x, y, bw, bh = cv2.boundingRect(m)
        if bw == 0 or bh == 0:
            return
        sl = (slice(y, y + bh), slice(x, x + bw))
        k = m[sl].astype(np.float32) * np.float32(alpha / 255)
        self._p[sl] = self._p[sl] * (1 - k)[..., None] + k[..., None] * np.float32(color)
        self._a[sl] = self._a[sl] * (1 - k) + k

    def freeze(self) -> _Layer:
        """Keep the covered part as rectangles of 16 × 16 px tiles: the layer's colour
        and the weights of the frame (1 − alpha) and of the colour (alpha), for
        :func:`cv2.blendLinear` on a few small slices."""
        assert self._p is not None
        a, p, t = self._a, self._p, _TILE
        h, w = a.shape
        cover = np.zeros((-(-h // t) * t, -(-w // t) * t), bool)
        cover[:h, :w] = a > 1 / 512
        rows, cols = cover.shape[0] // t, cover.shape[1] // t
        occupied = cover.reshape(rows, t, cols, t).any(axis=(1, 3))
        # runs of occupied tiles along each tile row, then runs of rows with the same
        # span as one rectangle: a blend call costs more than its pixels
        spans: list[list[int]] = []  # [y0, y1, x0, x1] in tiles
        for i in range(rows):
            j = 0
            while j < cols:
                if not occupied[i, j]:
                    j += 1
                    continue
                k = j
                while k < cols and occupied[i, k]:
                    k += 1
                above = next((r for r in spans if r[1] == i and r[2:] == [j, k]), None)
                if above is not None:
                    above[1] = i + 1
                else:
                    spans.append([i, i + 1, j, k])
                j = k
        self.tiles: list[tuple[int, int, int, int, NDArray, NDArray, NDArray[np.uint8]]] = []
        for ty0, ty1, tx0, tx1 in spans:
            y0, y1, x0, x1 = ty0 * t, min(ty1 * t, h), tx0 * t, min(tx1 * t, w)
            alpha = a[y0:y1, x0:x1]
            # premultiplied colour back to colour where there is some (else unused)
            color = p[y0:y1, x0:x1] / np.maximum(alpha, 1e-6)[..., None]
            self.tiles.append(
                (
                    y0, y1, x0, x1,
                    np.ascontiguousarray(1 - alpha, np.float32),
                    np.ascontiguousarray(alpha, np.float32),
                    np.clip(np.rint(color), 0, 255).astype(np.uint8),
                )
            )  # fmt: skip
        self._p = None
        del self._a
        return self

    def blend(self, img: RGB) -> None:
        """Blend the layer onto ``img`` in place, on its own rectangles only (OpenCV:
        one vectorised call a rectangle, without the GIL)."""
        for y0, y1, x0, x1, w_img, w_layer, color in self.tiles:
            roi = img[y0:y1, x0:x1]
            cv2.blendLinear(roi, color, w_img, w_layer, dst=roi)


def _dial_geometry(h: int, w: int) -> tuple[int, tuple[int, int], float]:
    r = max(18, min(h, w) // 10)
    return r, (r + 10, r + 10), max(0.35, r / 60)


@functools.lru_cache(maxsize=8)
def _dial(h: int, w: int) -> _Layer:
    """The compass without its needle: a light disc, its ring, N E S W (N up on screen)."""
    r, c, fs = _dial_geometry(h, w)
    layer = _Layer(h, w)
    layer.add((255, 255, 255), 0.7, lambda m, v: cv2.circle(m, c, r + 6, v, -1, cv2.LINE_AA))
    layer.add((60, 60, 60), 1.0, lambda m, v: cv2.circle(m, c, r, v, 1, cv2.LINE_AA))
    marks = []
    for name, deg in (("N", 90.0), ("E", 0.0), ("S", -90.0), ("W", 180.0)):
        ux, uy = motion.unit_vector(deg)  # screen directions, right-ccw
        (tw, th), _ = cv2.getTextSize(name, _FONT, fs, 1)
        marks.append(
            (name, (int(c[0] + 0.78 * r * ux - tw / 2), int(c[1] + 0.78 * r * uy + th / 2)))
        )

    def letters(m: NDArray, v: int) -> None:
        for name, p in marks:
            cv2.putText(m, name, p, _FONT, fs, v, 1, cv2.LINE_AA)

    layer.add((90, 90, 90), 1.0, letters)
    return layer.freeze()


LineSpec = tuple[str, float, float, float, float]


def _line_specs(lines: Any) -> tuple[LineSpec, ...]:
    """Lines as (name, x1, y1, x2, y2): CountingLine s (or a LineCounter's), or tuples
    ``(name, x1, y1, x2, y2)`` / ``(x1, y1, x2, y2)`` (named L1, L2, …)."""
    out = []
    for i, ln in enumerate(getattr(lines, "lines", lines)):
        if hasattr(ln, "x1"):
            out.append((str(ln.name), float(ln.x1), float(ln.y1), float(ln.x2), float(ln.y2)))
        else:
            v = tuple(ln)
            name, xy = (f"L{i + 1}", v) if len(v) == 4 else (str(v[0]), v[1:5])
            out.append((name, *(float(c) for c in xy)))  # type: ignore[arg-type]
    return tuple(out)  # type: ignore[return-value]


def _fixed(x: float, y: float) -> tuple[int, int]:
    return int(round(x * (1 << _SHIFT))), int(round(y * (1 << _SHIFT)))


@functools.lru_cache(maxsize=8)
def _lines_layer(
    h: int, w: int, specs: tuple[LineSpec, ...], reference: str, scale: float
) -> _Layer:
    """Each line's segment, its name (at its first end) and an arrow along each heading
    (its two normals, near its far end), with where each heading's label goes."""
    from .objects.lines import CountingLine  # the headings are the line's own

    layer = _Layer(h, w)
    size = float(min(48, max(20, min(h, w) // 10)))
    dark = (0, 0, 0)
    for name, x1, y1, x2, y2 in specs:
        ln = CountingLine(name, x1, y1, x2, y2)
        p, q = _fixed(x1 * scale, y1 * scale), _fixed(x2 * scale, y2 * scale)
        layer.add(dark, 0.6, lambda m, v, p=p, q=q: cv2.line(m, p, q, v, 5, cv2.LINE_AA, _SHIFT))
        layer.add(
            LINE_COLOR, 1, lambda m, v, p=p, q=q: cv2.line(m, p, q, v, 2, cv2.LINE_AA, _SHIFT)
        )
        # the heading arrows near the far end on a long line (off the traffic's middle)
        f = 0.85 if ln.length * scale > 8 * size else 0.5
        mx, my = (x1 + f * (x2 - x1)) * scale, (y1 + f * (y2 - y1)) * scale
        nx, ny = ln.normal
        for i, (deg, sgn) in enumerate(zip(ln.headings(reference=reference), (1, -1), strict=True)):
            ux, uy = sgn * nx, sgn * ny
            tip = (mx + size * ux, my + size * uy)
            sh, hd = _arrow_polylines(
                np.array([mx + 5 * ux]), np.array([my + 5 * uy]), np.array([tip[0]]),
                np.array([tip[1]]), tip=0.35,
            )  # fmt: skip
            layer.add(dark, 0.6, lambda m, v, sh=sh, hd=hd: _polyarrows(m, sh, hd, v, 5))
            layer.add(LINE_COLOR, 1, lambda m, v, sh=sh, hd=hd: _polyarrows(m, sh, hd, v, 2))
            layer.labels.append((name, i, deg, tip, (ux, uy)))
        (tw, th), _ = cv2.getTextSize(name, _FONT, 0.5, 1)
        org = (
            int(min(max(x1 * scale + 6, 2), w - tw - 2)),
            int(min(max(y1 * scale - 6, th + 2), h - 4)),
        )
        layer.add(
            dark,
            0.8,
            lambda m, v, o=org, s=name: cv2.putText(m, s, o, _FONT, 0.5, v, 3, cv2.LINE_AA),
        )
        layer.add(
            LINE_COLOR,
            1,
            lambda m, v, o=org, s=name: cv2.putText(m, s, o, _FONT, 0.5, v, 1, cv2.LINE_AA),
        )
    return layer.freeze()


def _outlined(img: RGB, text: str, org: tuple[int, int], fs: float, color: Any) -> None:
    cv2.putText(img, text, org, _FONT, fs, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, _FONT, fs, color, 1, cv2.LINE_AA)


def draw_lines(
    img: RGB,
    lines: Any,
    counts: Any = None,
    *,
    reference: str = "right-ccw",
    scale: float = 1.0,
) -> None:
    """Draw counting lines onto ``img`` (RGB, in place): each segment with its name, an
    arrow along each heading and, beside it, the heading and its running count.

    Parameters
    ----------
    lines : CountingLine s, a LineCounter, or tuples (name, x1, y1, x2, y2)
        Source pixels, y down; ``scale`` (frame px per source px) puts them on ``img``.
    counts : LineCounter or dict, optional
        Crossings so far per line and heading: a LineCounter (its ``counts(name)``) or
        ``{name: (heading 0, heading 1)}``; without it only the headings are written.
    reference : str
        The reference the headings are written in.
    """
    h, w = img.shape[:2]
    specs = _line_specs(lines)
    if not specs:
        return
    layer = _lines_layer(h, w, specs, reference, float(scale))
    layer.blend(img)
    if counts is None and hasattr(lines, "counts"):
        counts = lines
    for name, i, deg, tip, (ux, uy) in layer.labels:
        n = None
        if counts is not None:
            c = counts.counts(name) if hasattr(counts, "counts") else counts.get(name)
            n = None if c is None else int(c[i])
        text = f"{deg:.0f} deg" + ("" if n is None else f": {n}")
        (tw, th), _ = cv2.getTextSize(text, _FONT, 0.5, 1)
        cx = tip[0] + ux * (6 + tw / 2)
        cy = tip[1] + uy * (6 + th)
        org = (int(min(max(cx - tw / 2, 2), w - tw - 2)), int(min(max(cy + th / 2, th + 2), h - 3)))
        _outlined(img, text, org, 0.5, (255, 255, 255))


def _track_data(tr: Any) -> tuple[Any, Any, Any, Any]:
    if isinstance(tr, Mapping):
        return tr["id"], tr["box"], tr.get("trail", ()), tr.get("velocity")
    return tr.id, tr.box, getattr(tr, "trail", ()), getattr(tr, "velocity", None)


def draw_tracks(
    img: RGB,
    tracks: Any,
    *,
    scale: float = 1.0,
    arrow_s: float = 0.5,
    arrows: bool = True,
    trail: int = 15,
) -> None:
    """Draw tracked objects onto ``img`` (RGB, in place): per track its short trail, its
    box, its id and an arrow of its velocity, all in the track's colour (:func:`track_color`).

    Parameters
    ----------
    tracks : iterable
        :class:`~flowdir.objects.Track` s, or mappings with ``id``, ``box`` (x, y, w, h),
        ``trail`` ([(x, y), …], optional) and ``velocity`` ((vx, vy), optional): source
        pixels, y down, px/s; ``scale`` (frame px per source px) puts them on ``img``.
    arrow_s : float
        The arrow goes where the object gets in this many seconds (at least 8 px, at most
        a third of the frame).
    arrows : bool
        Draw the velocity arrows (off on a still pair).
    trail : int
        The last positions of the trail drawn.
    """
    h, w = img.shape[:2]
    longest = max(h, w) / 3
    for tid, box, path, vel in map(_track_data, tracks):
        col = track_color(tid)
        x, y, bw, bh = (float(v) * scale for v in box)
        pts = list(path)[-trail:]
        if len(pts) > 1:
            line = np.rint(np.asarray(pts, np.float64) * (scale * (1 << _SHIFT))).astype(np.int32)
            cv2.polylines(img, [line], False, col, 2, cv2.LINE_AA, _SHIFT)
        p0, p1 = (int(round(x)), int(round(y))), (int(round(x + bw)), int(round(y + bh)))
        cv2.rectangle(img, p0, p1, (0, 0, 0), 4)
        cv2.rectangle(img, p0, p1, col, 2)
        if arrows and vel is not None:
            vx, vy = float(vel[0]), float(vel[1])
            speed = math.hypot(vx, vy)
            if math.isfinite(speed) and speed > 0:
                n = min(max(speed * arrow_s * scale, 8.0), longest) / speed
                cx, cy = np.array([x + bw / 2]), np.array([y + bh / 2])
                sh, hd = _arrow_polylines(cx, cy, cx + vx * n, cy + vy * n)
                _polyarrows(img, sh, hd, (0, 0, 0), 5)
                _polyarrows(img, sh, hd, col, 2)
        label = str(tid)
        (tw, th), _ = cv2.getTextSize(label, _FONT, 0.45, 1)
        ly = p0[1] - 4 if p0[1] - th - 7 >= 0 else p1[1] + th + 6
        cv2.rectangle(img, (p0[0] - 1, ly - th - 3), (p0[0] + tw + 4, ly + 3), col, -1)
        cv2.putText(img, label, (p0[0] + 2, ly), _FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)


def _camera_note(stats: FlowStats) -> str | None:
    """What the camera did, when it moved: its kind (pan, forward, …) and the scene's motion."""
    cam = stats.camera
    if cam is None:
        return None
    kind = getattr(cam, "kind", "") or ""
    moved = math.isfinite(cam.direction)
    if kind == "still" or not (kind or moved):
        return None
    note = f"camera: {kind or 'moves'}"
    if moved:
        deg = float(motion.to_degrees(cam.direction, stats.units))
        note += f", scene {cam.speed:.3g} {stats.speed_unit} {deg:.0f} deg"
    return note
