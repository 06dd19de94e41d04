"""Pictures of flow: Middlebury colour coding with its legend, arrows, rose plots.

Images are RGB ``uint8`` arrays (H, W, 3); ``save_png`` writes them. Every angle
comes from :mod:`flowdir.motion`; the pictures write the reference they use.
"""

from __future__ import annotations

import functools
import io
import math
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import cv2
import numpy as np
from numpy.typing import NDArray

from . import circular, motion
from .field import FlowField, FlowStats
from .motion import FlowdirError
from .overlay import (
    _FONT,
    _SHIFT,
    _arrow_polylines,
    _camera_note,
    _dial,
    _dial_geometry,
    _line_specs,
    _polyarrows,
    _track_data,
    draw_lines,
    draw_tracks,
    track_color,
)

__all__ = [
    "PYPLOT_LOCK",
    "annotate_frame",
    "annotation",
    "arrows",
    "color_legend",
    "draw_lines",
    "draw_tracks",
    "flow_to_color",
    "flow_with_legend",
    "pair_pictures",
    "picture_format",
    "png_bytes",
    "rose",
    "save_png",
    "timeline",
    "track_color",
]

RGB = NDArray[np.uint8]

#: pyplot keeps global state: hold this while a figure is made and saved when other
#: threads may draw too (the web server's).
PYPLOT_LOCK = threading.Lock()


def _color_wheel() -> NDArray[np.float64]:
    """The 55-colour wheel of Baker et al.: red → yellow → green → cyan → blue → magenta."""
    segments = (
        (15, (255, 0, 0), (255, 255, 0)),
        (6, (255, 255, 0), (0, 255, 0)),
        (4, (0, 255, 0), (0, 255, 255)),
        (11, (0, 255, 255), (0, 0, 255)),
        (13, (0, 0, 255), (255, 0, 255)),
        (6, (255, 0, 255), (255, 0, 0)),
    )
    rows = []
    for n, start, end in segments:
        i = np.arange(n)[:, None]
        # the reference code floors 255·i/n for the rising or falling channel
        ramp = np.floor(255 * i / n)
        s, e = np.array(start, float), np.array(end, float)
        rows.append(np.where(e > s, s + ramp, np.where(e < s, s - ramp, s)))
    return np.vstack(rows)


_WHEEL = _color_wheel()


def flow_to_color(
    dx: NDArray, dy: NDArray, *, max_flow: float | None = None, valid: NDArray | None = None
) -> RGB:
    """Middlebury colour coding: hue = direction, saturation = speed / ``max_flow``.

    Parameters
    ----------
    dx, dy : ndarray (H, W)
        Displacement in pixels, image axes (y down).
    max_flow : float, optional
        Length (px) that reaches full saturation; default the largest length.
    valid : ndarray of bool, optional
        Pixels outside it are drawn black.

    Returns
    -------
    ndarray (H, W, 3) uint8, RGB. Right is red, down yellow-orange, left cyan,
    up blue-violet; still pixels white.

    References
    ----------
    S. Baker, D. Scharstein, J. P. Lewis, S. Roth, M. J. Black, R. Szeliski,
    "A Database and Evaluation Methodology for Optical Flow", IJCV 2011
    (the colour coding of its ``flowToColor``/``computeColor``).
    """
    dx = np.asarray(dx, np.float64)
    dy = np.asarray(dy, np.float64)
    mag = np.hypot(dx, dy)
    top = float(mag.max()) if max_flow is None else float(max_flow)
    rad = mag / top if top > 0 else np.zeros_like(mag)
    # the reference code takes atan2(−v, −u)/π: the direction of (−u, −v) measured
    # clockwise from right in image axes, i.e. reference right-cw of the negated flow
    a = np.nan_to_num(motion.direction(-dx, -dy, reference="right-cw", units="rad")) / math.pi
    out = _wheel_colors(a, rad)
    if valid is not None:
        out[~np.asarray(valid, bool)] = 0
    return out


def _wheel_colors(a: NDArray[np.float64], rad: NDArray[np.float64]) -> RGB:
    """The wheel's colours (uint8 RGB) of directions ``a`` (atan2(−v, −u) / π, in
    (−1, 1]) at lengths ``rad`` (1: full saturation; beyond, darker)."""
    ncols = len(_WHEEL)
    fk = (a + 1) / 2 * (ncols - 1)
    k0 = np.floor(fk).astype(int)
    k1 = (k0 + 1) % ncols
    f = (fk - k0)[..., None]
    col = ((1 - f) * _WHEEL[k0] + f * _WHEEL[k1]) / 255.0
    r = rad[..., None]
    col = np.where(r <= 1, 1 - r * (1 - col), col * 0.75)  # out of range: darker
    return np.floor(255 * col).astype(np.uint8)


def _arrow_colors(u: NDArray[np.float64], v: NDArray[np.float64], top: float) -> RGB:
    """:func:`flow_to_color` of 1-D displacements that all have a length (> 0 px) and a
    finite ``top`` > 0: their direction by :func:`motion.direction`, as there."""
    rad = np.hypot(u, v) / top
    a = np.asarray(motion.direction(-u, -v, reference="right-cw", units="rad"), np.float64)
    return _wheel_colors(a / math.pi, rad)


def _percentile95(x: NDArray) -> float:
    """``float(np.percentile(x, 95))`` of a 1-D float array without NaN (numpy's linear
    method: the two neighbours by partition, its interpolation in x's dtype)."""
    n = x.size
    vi = (n - 1) * 0.95
    lo = int(math.floor(vi))
    hi = min(lo + 1, n - 1)
    g = vi - lo
    part = np.partition(x, [lo, hi] if hi != lo else lo)
    a, b = part[lo], part[hi]
    d = b - a
    return float(b - d * (1 - g)) if g >= 0.5 else float(a + d * g)


def color_legend(size: int = 151, *, reference: str = "right-ccw") -> RGB:
    """The colour wheel as a legend: the colour a displacement towards each point gets.

    The 0° and +90° directions of ``reference`` are marked on it.
    """
    c = (size - 1) / 2
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float64)
    dx, dy = (xs - c) / c, (ys - c) / c
    img = flow_to_color(dx, dy, max_flow=1.0)
    img[np.hypot(dx, dy) > 1] = 255
    font, fs = cv2.FONT_HERSHEY_SIMPLEX, max(0.3, size / 300)
    for deg, label in ((0, "0"), (90, "+90")):
        ux, uy = motion.unit_vector(deg, reference=reference)
        p = (int(round(c + 0.55 * c * ux)), int(round(c + 0.55 * c * uy)))
        cv2.arrowedLine(img, (int(c), int(c)), p, (0, 0, 0), 1, cv2.LINE_AA, tipLength=0.2)
        (tw, th), _ = cv2.getTextSize(label, font, fs, 1)
        t = (int(round(c + 0.75 * c * ux - tw / 2)), int(round(c + 0.75 * c * uy + th / 2)))
        cv2.putText(img, label, t, font, fs, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.circle(img, (int(c), int(c)), int(c), (90, 90, 90), 1, cv2.LINE_AA)
    return img


def _caption(img: RGB, lines: list[str]) -> RGB:
    """``img`` with a white band of text below it, wrapped to the image width.

    OpenCV's fonts have no degree sign, so "°" is written "deg".
    """
    import textwrap

    w = img.shape[1]
    font, size = cv2.FONT_HERSHEY_SIMPLEX, 0.4
    sample = "the quick brown fox jumps over 0123456789, (x) = y; "
    char_w = cv2.getTextSize(sample, font, size, 1)[0][0] / len(sample)
    wrapped = [
        part
        for line in lines
        for part in textwrap.wrap(line.replace("°", " deg"), max(20, int((w - 12) / char_w)))
    ]
    band = np.full((15 * len(wrapped) + 8, w, 3), 255, np.uint8)
    for i, line in enumerate(wrapped):
        cv2.putText(band, line, (6, 15 + 15 * i), font, size, (20, 20, 20), 1, cv2.LINE_AA)
    return np.vstack([img, band])


def _axes_line(reference: str) -> str:
    ref = motion.REFERENCES[reference]
    return f"x right, y down (image axes); angles {reference}: {ref.label}"


def flow_with_legend(
    flow: FlowField, *, reference: str = "right-ccw", max_flow: float | None = None
) -> RGB:
    """Colour-coded flow with its legend wheel in the corner and the conventions written."""
    img = flow_to_color(flow.dx, flow.dy, max_flow=max_flow, valid=flow.valid)
    h, w = img.shape[:2]
    size = max(61, min(151, min(h, w) // 3) | 1)
    legend = color_legend(size, reference=reference)
    img[4 : 4 + size, w - size - 4 : w - 4] = legend
    top = float(np.hypot(flow.dx, flow.dy).max()) if max_flow is None else max_flow
    return _caption(
        img,
        [f"colour = direction, saturation = length (full at {top:.3g} px)", _axes_line(reference)],
    )


@functools.lru_cache(maxsize=8)
def _arrow_grid(h: int, w: int, step: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Rows and columns (flat) of the arrows' grid points, the same every frame."""
    ys, xs = np.mgrid[step // 2 : h : step, step // 2 : w : step]
    ys, xs = ys.ravel(), xs.ravel()
    ys.flags.writeable = xs.flags.writeable = False  # shared by every frame
    return ys, xs


_Samples = tuple[NDArray[np.intp], NDArray[np.intp], NDArray, NDArray, NDArray | None]


def _arrow_samples(flow: FlowField, step: int) -> _Samples:
    """The flow at the arrows' grid points: rows, columns, dx, dy and valid (or None),
    copies a few hundred long, all that the arrows read of the flow."""
    h, w = flow.shape
    ys, xs = _arrow_grid(h, w, step)
    valid = None if flow.valid is None else flow.valid[ys, xs]
    return ys, xs, flow.dx[ys, xs], flow.dy[ys, xs], valid


def _draw_arrows(
    img: RGB, samples: _Samples, step: int, scale: float | None, floor: float
) -> float:
    """Draw the flow's arrows (:func:`_arrow_samples`) onto ``img`` in place; returns the
    scale used.

    Each arrow is drawn dark and wide, then in its direction's colour (a touch darker
    than the wheel); arrows of about the same colour are drawn in one call. Few calls
    with whole arrays, not a call per arrow: the video draws this on every pair.
    """
    ys, xs, u, v, valid = samples
    length = np.hypot(u, v)
    keep = length > floor
    if valid is not None:
        keep &= valid
    if not keep.any():
        return 1.0 if scale is None else scale
    u, v, length = u[keep].astype(np.float64), v[keep].astype(np.float64), length[keep]
    if scale is None:
        p95 = _percentile95(length)
        scale = 0.9 * step / p95 if p95 > 0 else 1.0
    x0, y0 = xs[keep].astype(np.float64), ys[keep].astype(np.float64)
    shafts, heads = _arrow_polylines(x0, y0, x0 + scale * u, y0 + scale * v)
    # the dark, 2 px wide outline (not anti-aliased: 5× cheaper) as one path per arrow,
    # barb, tip, barb, tip, tail: drawing tip → barb twice changes no pixel of a LINE_8 line
    path = np.concatenate([heads, heads[:, 1:2], shafts[:, :1]], axis=1)
    cv2.polylines(img, (path + (1 << (_SHIFT - 1))) >> _SHIFT, False, (0, 0, 0), 2, cv2.LINE_8)
    colors = _arrow_colors(u, v, float(length.max())).astype(np.int32) * 3 // 4
    q = colors // 16
    key = q[:, 0] * 256 + q[:, 1] * 16 + q[:, 2]
    order = np.argsort(key, kind="stable")
    key, colors, shafts, heads = key[order], colors[order], shafts[order], heads[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    means = np.add.reduceat(colors, starts, axis=0) // np.diff(np.r_[starts, len(key)])[:, None]
    for a, b, c in zip(starts, [*starts[1:], len(key)], means.tolist(), strict=True):
        _polyarrows(img, shafts[a:b], heads[a:b], tuple(c), 1)
    return scale


def arrows(
    frame: NDArray,
    flow: FlowField,
    *,
    step: int | None = None,
    scale: float | None = None,
    noise_floor: float | None = None,
    reference: str = "right-ccw",
) -> RGB:
    """Arrows of the flow over the first frame.

    Parameters
    ----------
    frame : ndarray
        The first frame (gray, RGB, any dtype that converts to uint8).
    step : int, optional
        Grid spacing in px; default about 20 arrows across the short side.
    scale : float, optional
        Arrow length per px of displacement; default so that the 95th percentile
        of moving lengths draws 0.9 grid steps long (motion stays visible even
        when it is sub-pixel). The caption says the scale.
    noise_floor : float, optional
        Shorter displacements get no arrow (default: the field's noise floor).
    """
    img = _rgb(frame)
    if img.shape[:2] != flow.shape:
        raise FlowdirError(
            f"frame is {img.shape[1]}×{img.shape[0]} but the flow is "
            f"{flow.shape[1]}×{flow.shape[0]}"
        )
    step = step or max(12, min(flow.shape) // 20)
    floor = flow.noise_floor() if noise_floor is None else noise_floor
    img = (img.astype(np.float32) * 0.75 + 64).astype(np.uint8)  # fade so arrows stand out
    scale = _draw_arrows(img, _arrow_samples(flow, step), step, scale, floor)
    return _caption(
        img,
        [
            f"arrows: every {step} px, drawn {scale:.3g}x the displacement; "
            f"still below {floor:.3g} px",
            _axes_line(reference),
        ],
    )


def annotate_frame(
    frame: NDArray,
    flow: FlowField,
    stats: FlowStats,
    *,
    t: float | None = None,
    alert: bool = False,
    step: int | None = None,
    scale: float | None = None,
    tracks: Any = (),
    lines: Any = (),
    line_counts: Any = None,
    still: bool | None = None,
    reference: str | None = None,
    coords_scale: float = 1.0,
) -> RGB:
    """A video frame with the flow's arrows, a compass, tracked objects and counting lines.

    The compass has N up on screen; its needle points the way things move, with
    the speed and the direction (in the statistics' reference) written beside it, and
    a note of what the camera did when it moved (its kind: pan, forward, …). A still
    pair (``still``, by default when the statistics have no direction) gets no arrows
    and reads "still". Tracks (:func:`draw_tracks`) and lines with their running counts
    (:func:`draw_lines`, headings in ``reference``, by default the statistics') are in
    source pixels: ``coords_scale`` (frame px per source px) puts them on the frame.
    An alert draws a red border and "AGAINST EXPECTED DIRECTION".

    Drawn on one copy of the frame; what does not change between frames (the dial, the
    lines) is drawn once and blended on its own pixels.
    """
    return annotation(
        frame, flow, stats, t=t, alert=alert, step=step, scale=scale, tracks=tracks,
        lines=lines, line_counts=line_counts, still=still, reference=reference,
        coords_scale=coords_scale,
    )()  # fmt: skip


def annotation(
    frame: NDArray,
    flow: FlowField,
    stats: FlowStats,
    *,
    t: float | None = None,
    alert: bool = False,
    step: int | None = None,
    scale: float | None = None,
    tracks: Any = (),
    lines: Any = (),
    line_counts: Any = None,
    still: bool | None = None,
    reference: str | None = None,
    coords_scale: float = 1.0,
) -> Callable[[], RGB]:
    """:func:`annotate_frame` in two steps: what it reads, read now; the drawing, when the
    returned function is called (in another thread, say), with no argument.

    What changes after the call is read now: the flow at the arrows' grid points (the
    whole flow is not kept), the tracks' ids, boxes, trails and velocities, the lines'
    counts so far. The frame and the statistics are kept as they are: they must not
    change before the drawing (a pipeline's colour frames and FlowStats do not).
    """
    h, w = np.shape(frame)[:2]
    if (h, w) != flow.shape:
        raise FlowdirError(f"frame is {w}×{h} but the flow is {flow.shape[1]}×{flow.shape[0]}")
    still = not stats.moving if still is None else bool(still)
    step = step or max(24, min(h, w) // 12)
    samples = None if still else _arrow_samples(flow, step)
    snap = []  # a track's box, trail and velocity change with the next pairs
    for tid, box, trail, vel in map(_track_data, tracks):
        snap.append({"id": tid, "box": box, "trail": list(trail), "velocity": vel})
    specs = _line_specs(lines) if lines else ()
    counts = line_counts
    if counts is None and hasattr(lines, "counts"):
        counts = lines
    if counts is not None and specs:
        get = counts.counts if hasattr(counts, "counts") else counts.get
        counts = {n: get(n) for n, *_ in specs}
    return functools.partial(
        _draw_annotation, frame, samples, stats, t=t, alert=alert, step=step, scale=scale,
        tracks=snap, lines=specs, line_counts=counts, still=still,
        reference=reference or stats.reference, coords_scale=coords_scale,
        has_dt=flow.dt is not None,
    )  # fmt: skip


def _draw_annotation(
    frame: NDArray,
    samples: _Samples | None,
    stats: FlowStats,
    *,
    t: float | None,
    alert: bool,
    step: int,
    scale: float | None,
    tracks: list[dict[str, Any]],
    lines: tuple[Any, ...],
    line_counts: Any,
    still: bool,
    reference: str,
    coords_scale: float,
    has_dt: bool,
) -> RGB:
    """:func:`annotate_frame`'s drawing, from what :func:`annotation` read."""
    img = _rgb(frame)
    if np.may_share_memory(img, frame):
        img = img.copy()
    h, w = img.shape[:2]
    if samples is not None:
        floor = stats.noise_floor * coords_scale  # the statistics are in source pixels
        _draw_arrows(img, samples, step, scale, floor)
    if lines:
        draw_lines(img, lines, line_counts, reference=reference, scale=coords_scale)
    _dial(h, w).blend(img)
    r, c, fs = _dial_geometry(h, w)
    if not still and stats.moving:
        ux, uy = motion.unit_vector(
            stats.dominant_direction, reference=stats.reference, units=stats.units
        )
        tip = (int(round(c[0] + 0.62 * r * ux)), int(round(c[1] + 0.62 * r * uy)))
        cv2.arrowedLine(img, c, tip, (200, 30, 30), 3, cv2.LINE_AA, tipLength=0.3)
        deg = float(motion.to_degrees(stats.dominant_direction, stats.units))
        text = f"{stats.speed_median:.3g} {stats.speed_unit}  {deg:.1f} deg {stats.compass}"
    else:
        text = "still"
    texts = [text, f"({stats.reference})" + ("" if t is None else f"  t={t:.2f} s")]
    note = _camera_note(stats)
    if note:
        texts.append(note)
    lh = int(26 * fs / 0.5)
    width = max(cv2.getTextSize(s, _FONT, fs * 1.1, 1)[0][0] for s in texts)
    x0, y0 = c[0] + r + 12, max(0, c[1] - lh // 2 - 4)
    x1, y1 = min(x0 + width + 12, w), min(y0 + lh * len(texts) + 6, h)
    if x1 > x0 and y1 > y0:
        panel = img[y0:y1, x0:x1]
        panel[:] = (panel.astype(np.uint16) * 115 >> 8).astype(np.uint8)  # 45 % of the frame
    for i, s in enumerate(texts):
        p = (x0 + 6, y0 + lh * (i + 1) - 6)
        cv2.putText(img, s, p, _FONT, fs * 1.1, (255, 255, 255), 1, cv2.LINE_AA)
    if tracks:
        # over the dial and the panel: a box's id label above its top-left corner was
        # hidden under the panel whenever a car passed beneath it
        secs = 0.5 if has_dt else 10.0  # px/pair without dt: ten pairs ahead
        draw_tracks(img, tracks, scale=coords_scale, arrows=not still, arrow_s=secs)
    if alert:
        cv2.rectangle(img, (2, 2), (w - 3, h - 3), (230, 0, 0), 6)
        cv2.putText(
            img, "AGAINST EXPECTED DIRECTION", (14, h - 16), _FONT, fs * 1.2, (230, 0, 0), 2,
            cv2.LINE_AA,
        )  # fmt: skip
    return img


def _rgb(frame: NDArray) -> RGB:
    a = np.asarray(frame)
    if a.dtype != np.uint8:
        a = a.astype(np.float64)
        hi = 65535.0 if a.max() > 255 else (1.0 if a.max() <= 1.0 else 255.0)
        a = np.clip(a / hi * 255.0, 0, 255).astype(np.uint8)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    elif a.ndim == 3 and a.shape[2] == 4:
        a = a[..., :3]
    return np.ascontiguousarray(a)


_ZERO_LOCATION = {"right": "E", "up": "N", "left": "W", "down": "S"}


def rose(
    hist: circular.Histogram,
    *,
    stats: FlowStats | None = None,
    path: str | Path | BinaryIO | None = None,
    title: str = "direction histogram",
) -> Any:
    """Polar histogram of directions drawn in its reference, dominant direction marked.

    The plot's 0° and turn follow the histogram's reference, so the picture shows
    directions as they appear on screen. Returns the matplotlib figure; with
    ``path`` (a file name or a binary file) it is also saved as PNG and closed.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    ref = motion.REFERENCES[hist.reference]
    theta = motion.to_radians(hist.centers, hist.units)
    width = float(motion.to_radians(hist.width, hist.units))
    fig = plt.figure(figsize=(5.2, 5.6))
    ax = fig.add_subplot(projection="polar")
    ax.set_theta_zero_location(_ZERO_LOCATION[ref.zero])
    ax.set_theta_direction(1 if ref.turn == "ccw" else -1)
    ax.bar(
        theta, hist.fractions, width=width * 0.95, color="tab:blue", alpha=0.7, edgecolor="white"
    )
    if stats is not None and stats.moving:
        d = float(motion.to_radians(stats.dominant_direction, stats.units))
        top = float(hist.fractions.max()) or 1.0
        ax.annotate(
            "",
            xy=(d, top),
            xytext=(0, 0),
            arrowprops={"arrowstyle": "-|>", "color": "tab:red", "lw": 2.5},
        )
        deg = float(motion.to_degrees(stats.dominant_direction, stats.units))
        ax.set_xlabel(
            f"dominant {deg:.1f}° ({stats.compass}), coherence {stats.coherence:.2f}",
            color="tab:red",
        )
    ax.set_yticklabels([])
    weight = "length-weighted" if hist.weights == "magnitude" else "pixel count"
    ax.set_title(
        f"{title} ({weight})\n{hist.reference}: {ref.label} (image y axis down)", fontsize=9
    )
    fig.tight_layout()
    if path is not None:
        try:
            fig.savefig(path, format="png", dpi=100)
        finally:
            plt.close(fig)
    return fig


def png_bytes(image: RGB) -> bytes:
    """An RGB image as PNG bytes."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 RGB image
        raise RuntimeError("could not encode a PNG")
    return buf.tobytes()


def pair_pictures(
    first: RGB | NDArray[np.uint8],
    flow: FlowField,
    stats: FlowStats,
    hist: circular.Histogram,
    reference: str,
) -> dict[str, bytes]:
    """PNGs of a pair, by name: ``color`` (flow with its legend), ``arrows``
    (over ``first``, RGB or gray), ``rose`` (the histogram, dominant direction marked)."""
    out = {
        "color": png_bytes(flow_with_legend(flow, reference=reference)),
        "arrows": png_bytes(
            arrows(first, flow, noise_floor=stats.noise_floor, reference=reference)
        ),
    }
    buf = io.BytesIO()
    with PYPLOT_LOCK:
        rose(hist, stats=stats, path=buf)
    out["rose"] = buf.getvalue()
    return out


#: Picture formats by file suffix, as matplotlib names them.
PICTURE_FORMATS = {".png": "png", ".jpg": "jpeg", ".jpeg": "jpeg"}


def picture_format(path: str | Path, *, what: str = "plot") -> str:
    """The format a picture's suffix names (``"png"`` or ``"jpeg"``); an unknown
    suffix is a :class:`FlowdirError` naming ``what`` and the suffixes known."""
    suffix = Path(path).suffix.lower()
    if suffix not in PICTURE_FORMATS:
        raise FlowdirError(
            f"{what} {path}: the suffix names the picture's format; use "
            f"{', '.join(PICTURE_FORMATS)} (got {suffix or 'none'})"
        )
    return PICTURE_FORMATS[suffix]


def save_png(path: str | Path, image: RGB) -> Path:
    """Write an RGB image as PNG (as JPEG for a ``.jpg``/``.jpeg`` name); the error
    names the file when it cannot be written."""
    p = Path(path)
    try:
        if p.suffix.lower() in (".jpg", ".jpeg"):
            _, buf = cv2.imencode(
                ".jpg", cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)
            )
            p.write_bytes(buf.tobytes())
        else:
            p.write_bytes(png_bytes(image))
    except OSError as exc:
        raise FlowdirError(f"{p}: cannot write the image ({exc.strerror})") from None
    return p


def timeline(
    rows: list[dict[str, Any]],
    *,
    events: list[dict[str, Any]] = (),  # type: ignore[assignment]
    path: str | Path | None = None,
    title: str = "",
    scope: str = "frame",
) -> Any:
    """Direction and speed over time, alerts shaded.

    The direction panel plots points, not a line, so a direction that crosses
    ±180° is not drawn as a jump across the panel; the smoothed direction is a
    line broken where it wraps. Its axis spans one turn centred on the mean
    direction, labelled with unwrapped values and, where they differ, the same
    direction as it is reported (``225 (=-135)``). With ``path`` the picture is
    saved in the format its suffix names (.png, .jpg or .jpeg) and closed.
    """
    fmt = picture_format(path) if isinstance(path, str | Path) else "png"
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    rs = [r for r in rows if r.get("scope", "frame") == scope]
    t = np.array([r["t"] for r in rs], float)
    d = np.array([np.nan if r["direction_deg"] is None else r["direction_deg"] for r in rs])
    sm = np.array(
        [
            np.nan if r.get("direction_smoothed_deg") is None else r["direction_smoothed_deg"]
            for r in rs
        ]
    )
    sp = np.array([r["speed"] for r in rs], float)
    ref = rs[0]["reference"] if rs else "right-ccw"
    unit = rs[0]["speed_unit"] if rs else "px/s"
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 5.6), sharex=True)
    # centre the direction axis on the clip's mean direction, so that a steady
    # direction near ±180° sits mid-panel instead of splitting across its edges
    mean = circular.mean_angle(d, reference=ref).direction if np.isfinite(d).any() else 0.0
    center = 0.0 if not np.isfinite(mean) else 45.0 * round(mean / 45.0)

    def recentre(a: NDArray) -> NDArray:
        return center + np.asarray(motion.angle_difference(a, center), float)

    ax1.plot(t, recentre(d), ".", ms=3, color="tab:blue", label="dominant direction")
    if np.isfinite(sm).any():
        sm_line = recentre(sm)
        jumps = np.abs(np.diff(sm_line)) > 180
        sm_line[1:][jumps] = np.nan  # break the line where it wraps
        ax1.plot(t, sm_line, "-", lw=1.2, color="tab:orange", label="smoothed")
    ax1.set_ylim(center - 180, center + 180)
    ticks = np.arange(center - 180, center + 181, 45)
    ax1.set_yticks(ticks)
    # one turn, labelled as one: the unwrapped value, and the reported one where it differs
    labels = []
    for v in ticks:
        w = float(motion.angle_difference(v, 0))
        labels.append(f"{v:.0f}" if w == v else f"{v:.0f} (={w:.0f})")
    ax1.set_yticklabels(labels)
    ax1.set_ylabel(f"direction (°)\n{ref}")
    ax1.legend(loc="upper right", fontsize=8)
    ax2.plot(t, sp, "-", color="tab:green")
    ax2.set_ylabel(f"speed ({unit})")
    ax2.set_xlabel("time (s)")
    for e in events:
        if e.get("scope", "frame") != scope:
            continue
        end = e["end"] if e["end"] is not None else (t.max() if t.size else e["start"])
        for ax in (ax1, ax2):
            ax.axvspan(e["start"], end, color="tab:red", alpha=0.15, lw=0)
    ref_label = motion.REFERENCES[ref].label if ref in motion.REFERENCES else ref
    ax1.set_title(
        (title + "\n" if title else "")
        + f"{ref}: {ref_label}; red = against the expected direction",
        fontsize=9,
    )
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    if path is not None:
        try:
            fig.savefig(path, format=fmt, dpi=100)
        finally:
            plt.close(fig)
    return fig
