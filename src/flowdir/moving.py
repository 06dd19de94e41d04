"""Which pixels move: motion the frames themselves confirm, not the flow alone.

A dense flow always says something, also on two frames that differ only by
compression noise: DIS fits a vector to every patch, and on an empty, still scene
those vectors are noise of 0.1–0.5 px per pair that a flow-only noise floor cannot
tell from slow motion. This module asks the frames instead. A pixel *moves* when

1. the frames changed there by more than their noise can explain: the residual of
   the *null hypothesis* (no motion, or only the camera's motion) is large, and
2. the flow explains that change: warping frame 1 back by the flow removes most of
   it (the warped residual is much smaller than the null residual), and
3. the flow differs from the null motion by more than a fraction of a pixel.

Both residuals are local means of |frame1(x + d) − g(frame0(x))| over a small
window, on half-resolution copies of the frames; ``g`` is a gain and offset fitted
between the aligned frames, so an auto-exposure step or a keyframe brightness
pulse changes nothing. The noise is estimated per pair from the frames (a trimmed
RMS of the residual, robust to H.264's mostly-zero differences), never from the
flow. :class:`Persistence` then keeps only what holds over consecutive pairs, so
compression flicker, which does not recur at one place, is dropped.

Whole-frame uniform motion (camera sway, a pan) is *camera* motion: pass it as
``camera`` (a :class:`flowdir.field.CameraMotion`, a ``(dx, dy)`` translation, or
``"translation"`` to take the median flow) and only motion relative to it counts.
Without ``camera`` a panning camera makes every textured pixel move, as it should.
"""

from __future__ import annotations

import functools
import math
import threading
from collections import deque
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from . import motion as _motion
from .field import CameraMotion, FlowField, _fit_camera
from .motion import FlowdirError

__all__ = [
    "MIN_NOISE",
    "MotionEvidence",
    "Persistence",
    "SceneMotion",
    "frame_noise",
    "motion_mask",
    "scene_motion",
]

#: Smallest noise σ (gray levels, of the half-resolution frame difference) ever used.
#: H.264 leaves most still pixels exactly unchanged (MAD 0); 8-bit rounding alone is
#: σ ≈ 0.29 per frame, 0.41 for a difference. 0.75 keeps a threshold above that.
MIN_NOISE = 0.75

# E[x² | |x| ≤ q] for x ~ N(0, 1) with q the 90 % two-sided quantile (1.6449):
# 1 − 2 q φ(q) / 0.9. The trimmed RMS divided by its root is σ for Gaussian noise.
_TRIM = 0.9
_TRIM_Q = 1.6448536269514722
_TRIM_FACTOR = math.sqrt(
    1 - 2 * _TRIM_Q * math.exp(-(_TRIM_Q**2) / 2) / math.sqrt(2 * math.pi) / _TRIM
)


@dataclass(frozen=True, eq=False)
class MotionEvidence:
    """What :func:`motion_mask` found for one pair of frames.

    Attributes
    ----------
    mask : (h, w) bool
        Moving cells on the evidence grid: cell (i, j) is full-resolution pixel
        (``step``·j, ``step``·i).
    step : int
        Grid step, px of the full frame (2: half resolution).
    noise : float
        Frame-difference noise σ used, gray levels (half-resolution frames).
    share : float
        Share of (valid) cells that move, 0..1.
    area : float
        Moving area in full-resolution px² (cells × step²).
    gain, offset : float
        The brightness map frame1 ≈ gain · frame0 + offset fitted to the pair.
    null_residual, flow_residual : (h, w) float32
        Local mean |frame1 − frame0| (gray levels) under the null motion and under
        the flow, both after the brightness map.
    """

    mask: NDArray[np.bool_]
    step: int
    noise: float
    share: float
    area: float
    gain: float
    offset: float
    null_residual: NDArray[np.float32]
    flow_residual: NDArray[np.float32]

    def full_mask(self, shape: tuple[int, int]) -> NDArray[np.bool_]:
        """The mask at full resolution ``shape`` (nearest cell)."""
        h, w = shape
        m = np.repeat(np.repeat(self.mask, self.step, 0), self.step, 1)[:h, :w]
        if m.shape != (h, w):
            m = np.pad(m, ((0, h - m.shape[0]), (0, w - m.shape[1])), mode="edge")
        return m


def _gray(name: str, frame: Any) -> NDArray:
    a = np.asarray(frame)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        a = cv2.cvtColor(a.astype(np.uint8) if a.dtype != np.uint8 else a, cv2.COLOR_BGR2GRAY)
    if a.ndim != 2 or a.size == 0:
        raise FlowdirError(f"{name} must be a gray (H, W) or BGR (H, W, 3) frame; got {a.shape}")
    return a if a.dtype == np.uint8 else a.astype(np.float32, copy=False)


def _down(img: NDArray, step: int) -> NDArray[np.float32]:
    """pyrDown ``log2(step)`` times (on uint8 where given: 3× faster), as float32."""
    while step > 1:
        img = cv2.pyrDown(img)
        step //= 2
    return img.astype(np.float32, copy=False)


_REDUCED: dict[tuple[int, int, tuple[int, ...]], tuple[NDArray, NDArray, NDArray]] = {}
_REDUCED_LOCK = threading.Lock()
_REDUCED_SIZE = 6


def _down_cached(img: NDArray, step: int) -> NDArray[np.float32]:
    """:func:`_down` of a uint8 frame, reused across pairs: a video frame is the second
    frame of pair k and the first of pair k + 1. Keyed by the array's identity, step
    and shape; the entry keeps the array (its id cannot be reused while cached) and a
    copy of its pixels, so a buffer refilled in place is recomputed, never stale."""
    if img.dtype != np.uint8 or step == 1 or not img.flags.c_contiguous:
        return _down(img, step)
    key = (id(img), step, img.shape)
    with _REDUCED_LOCK:
        hit = _REDUCED.get(key)
    if hit is not None and hit[0] is img and cv2.norm(img, hit[1], cv2.NORM_INF) == 0:
        return hit[2]
    out = _down(img, step)
    out.flags.writeable = False
    with _REDUCED_LOCK:
        _REDUCED[key] = (img, img.copy(), out)
        while len(_REDUCED) > _REDUCED_SIZE:
            del _REDUCED[next(iter(_REDUCED))]
    return out


@functools.lru_cache(maxsize=8)
def _base(h: int, w: int, k: int = 1) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Cell coordinates of every k-th cell of an h × w grid (read-only, cached)."""
    x, y = np.meshgrid(np.arange(0, w, k, dtype=np.float32), np.arange(0, h, k, dtype=np.float32))
    x.flags.writeable = y.flags.writeable = False
    return x, y


def _dot(a: NDArray, b: NDArray) -> float:
    """a · b of two 1-D vectors in float64, without BLAS: OpenBLAS splits a dot of
    ≥ 10⁴ elements over its threads, and on a loaded machine a 20 µs product then
    costs milliseconds (more than the rest of a pair's camera decision)."""
    return float(np.einsum("i,i->", a, b, dtype=np.float64))


def _gram(j: NDArray[np.float64], r: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """(jᵀ j, jᵀ r) of a tall Jacobian, single-threaded (OpenCV, einsum: no BLAS)."""
    return cv2.mulTransposed(j, True), np.einsum("ij,i->j", j, r)


def _trimmed_sigma(d: NDArray[np.float32]) -> float:
    """σ of Gaussian noise from the RMS of the 90 % smallest |d| (movers are the rest)."""
    a = np.abs(d[::4, ::4] if d.ndim == 2 else d[::4]).ravel()  # every 16th cell is plenty
    if a.size == 0:
        return MIN_NOISE
    k = max(int(_TRIM * a.size) - 1, 0)
    q = np.partition(a, k)[k]
    inside = a[a <= q]
    return float(np.sqrt(np.mean(inside * inside)) / _TRIM_FACTOR)


def _fit_gain(f0: NDArray[np.float32], f1: NDArray[np.float32]) -> tuple[float, float]:
    """Robust least squares f1 ≈ g·f0 + o on a subsample (two passes, outliers out)."""
    x = f0[::5, ::5].ravel()
    y = f1[::5, ::5].ravel()
    keep = np.ones(x.size, bool)
    g, o = 1.0, 0.0
    for _ in range(2):
        xs, ys = x[keep], y[keep]
        if xs.size < 16:
            break
        vx = xs.var()
        if vx < 1.0:  # a flat frame: only the offset is defined
            g, o = 1.0, float(np.median(ys - xs))
        else:
            g = float(((xs - xs.mean()) * (ys - ys.mean())).mean() / vx)
            g = min(max(g, 0.5), 2.0)
            o = float(ys.mean() - g * xs.mean())
        r = np.abs(y - (g * x + o))
        keep = r <= max(4.0 * float(r.mean()), 2.0)
    return g, o


def _translation(
    f0: NDArray[np.float32], f1: NDArray[np.float32], fx: NDArray, fy: NDArray
) -> tuple[np.float32, np.float32]:
    """The global translation (cells) frame0 → frame1: the median flow on textured cells,
    refined by two robust Gauss–Newton steps on the frames themselves.

    The plain median of a DIS flow over a flat car park was off by 0.3 px, enough for
    every high-contrast static edge to "move" under a camera that sways 0.5 px a pair.
    """
    # Every second cell each way (inside a 2-cell margin) is plenty for two unknowns.
    k = 3
    inner = (slice(2, -2, k), slice(2, -2, k))
    a = (f0[2:-2, 3:-1][::k, ::k] - f0[2:-2, 1:-3][::k, ::k]) * np.float32(0.5)
    b = (f0[3:-1, 2:-2][::k, ::k] - f0[1:-3, 2:-2][::k, ::k]) * np.float32(0.5)
    a = a.ravel()
    b = b.ravel()
    ref = f0[inner].ravel()
    g2 = a * a + b * b
    q = int(0.75 * g2.size)
    strong = g2 >= np.partition(g2, q)[q]
    tx = float(np.median(fx[inner].ravel()[strong]))
    ty = float(np.median(fy[inner].ravel()[strong]))
    bx, by = _base(*f0.shape, 1)
    px, py = bx[inner], by[inner]
    for _ in range(2):
        wf = cv2.remap(
            f1,
            px + np.float32(tx),
            py + np.float32(ty),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).ravel()
        r = wf - ref
        r -= np.float32(r.mean())  # an offset change is no motion
        keep = np.abs(r) <= max(3.0 * _trimmed_sigma(r), 1.0)  # movers out
        ak, bk, rk = a[keep], b[keep], r[keep]
        m = np.array([[_dot(ak, ak), _dot(ak, bk)], [_dot(ak, bk), _dot(bk, bk)]], np.float64)
        if m[0, 0] + m[1, 1] < 1.0:
            break
        if np.linalg.cond(m) > 1e6:
            break
        # wf(x + δ) ≈ wf + ∇f·δ, and ∇wf ≈ ∇f0 for small residual motion
        dx, dy = np.linalg.solve(m, -np.array([_dot(ak, rk), _dot(bk, rk)], np.float64))
        tx, ty = tx + float(dx), ty + float(dy)
        if abs(dx) + abs(dy) < 0.01:
            break
    return np.float32(tx), np.float32(ty)


def frame_noise(frame0: Any, frame1: Any, *, step: int = 2) -> float:
    """Robust σ (gray levels) of the pure-noise part of ``frame1 − frame0``.

    Parameters
    ----------
    frame0, frame1 : ndarray
        Two frames of one scene, gray (H, W) or BGR, any numeric dtype (gray levels).
    step : {1, 2, 4}
        Judge on frames reduced by this factor (:func:`cv2.pyrDown`), as
        :func:`motion_mask` does; the σ is that of the reduced difference.

    Returns
    -------
    float
        σ of the difference after a fitted gain/offset, from the RMS of its 90 %
        smallest values divided by what that gives for unit Gaussian noise (0.79),
        never below :data:`MIN_NOISE`. Up to 10 % of the frame may move without
        raising it. H.264 leaves most still pixels exactly equal, where a MAD would
        read 0; the trimmed RMS still sees the blocks it re-coded.

    References
    ----------
    Rousseeuw & Croux (1993), robust scale estimation; the trimmed-variance
    correction is the truncated-normal second moment.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> a = rng.normal(128, 20, (120, 160))
    >>> b = a + rng.normal(0, 4, a.shape)
    >>> 1.0 < frame_noise(a, b, step=1) < 6.0
    True
    """
    f0 = _down(_gray("frame0", frame0), _check_step(step))
    f1 = _down(_gray("frame1", frame1), step)
    if f0.shape != f1.shape:
        raise FlowdirError(f"frames differ in size: {f0.shape} vs {f1.shape}")
    g, o = _fit_gain(f0, f1)
    return max(_trimmed_sigma(f1 - (g * f0 + o)), MIN_NOISE)


def _check_step(step: int) -> int:
    if step not in (1, 2, 4):
        raise FlowdirError(f"step must be 1, 2 or 4; got {step}")
    return step


def _flow_grid(
    flow: FlowField | NDArray, shape: tuple[int, int], step: int
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_] | None]:
    if isinstance(flow, FlowField):
        dx, dy, valid = flow.dx, flow.dy, flow.valid
    else:
        arr = np.asarray(flow)
        if arr.ndim != 3 or arr.shape[2] != 2:
            raise FlowdirError(f"flow must be a FlowField or (H, W, 2); got {arr.shape}")
        dx, dy, valid = arr[..., 0], arr[..., 1], None
    h, w = shape
    sl = (slice(0, h * step, step), slice(0, w * step, step))
    if step > 1 and np.shape(dx) == (h * step, w * step):
        # every step-th pixel: INTER_NEAREST at an integer ratio reads pixel step·j
        # exactly, 5× faster than numpy's strided copy
        gx = cv2.resize(np.asarray(dx, np.float32), (w, h), interpolation=cv2.INTER_NEAREST)
        gy = cv2.resize(np.asarray(dy, np.float32), (w, h), interpolation=cv2.INTER_NEAREST)
        gx *= np.float32(1 / step)  # 1/2, 1/4: exact, as the division
        gy *= np.float32(1 / step)
    else:
        gx = np.ascontiguousarray(dx[sl], np.float32) / step
        gy = np.ascontiguousarray(dy[sl], np.float32) / step
    if gx.shape != (h, w):
        raise FlowdirError(f"flow of shape {np.shape(dx)} does not fit the frames")
    return gx, gy, None if valid is None else np.asarray(valid)[sl]


def motion_mask(
    frame0: Any,
    frame1: Any,
    flow: FlowField | NDArray,
    *,
    noise: float | None = None,
    camera: CameraMotion | tuple[float, float] | str | None = None,
    step: int = 2,
    window: int = 5,
    threshold: float = 2.0,
    explained: float = 0.5,
    min_flow: float = 0.25,
    grow: int = 2,
) -> MotionEvidence:
    """Pixels whose motion the frames confirm: the flow explains a change noise cannot.

    Parameters
    ----------
    frame0, frame1 : ndarray
        The pair the flow was computed on, gray (H, W) or BGR, gray levels.
    flow : FlowField or (H, W, 2) ndarray
        Flow from frame0 to frame1, px per pair, image axes (y down), full resolution.
        Cells the field marks invalid never move.
    noise : float, optional
        Frame-difference noise σ (gray levels, on the reduced frames), e.g. a running
        value from :class:`Persistence`; by default estimated from this pair
        (the smaller of the null and flow residuals' trimmed σ, see
        :func:`frame_noise`), never below :data:`MIN_NOISE`.
    camera : CameraMotion, (dx, dy), "translation" or None
        The null motion: what the background does. None: a fixed camera (zero
        motion). A :class:`~flowdir.field.CameraMotion` or a translation in px per
        pair: only motion relative to it counts. ``"translation"``: the median of the
        flow, a cheap model of camera sway or a pan.
    step : {1, 2, 4}
        Evidence grid step (px of the full frame); 2 (half resolution) matches the
        ``fast`` preset, whose DIS runs at half resolution.
    window : int
        Side (cells, odd) of the box over which residuals are averaged.
    threshold : float
        How far (in units of ``noise``) the null residual must exceed the flow
        residual, and exceed ``noise`` itself.
    explained : float
        The flow residual must be below this share of the null residual.
    min_flow : float
        Least difference (px per pair, full resolution) between the flow and the null
        motion.
    grow : int
        Cells (3 × 3 steps) by which the mask grows into cells that changed (null
        residual above ``threshold`` · noise) but that the flow does not explain: the
        object's border, where DIS (8 × 8 patches at half resolution) blurs the
        flow edge, and the background it uncovers. Growth starts only from explained
        cells, so it adds nothing where nothing moves.

    Returns
    -------
    MotionEvidence
        The boolean mask on the ``step`` grid, the noise σ, the moving share and
        area (px² of the full frame), the fitted gain/offset and both residuals.

    Raises
    ------
    FlowdirError
        Frames of other sizes or a flow that does not fit them, a bad ``step``.

    References
    ----------
    The null-versus-warped residual test is the change-detection view of motion
    segmentation (Aach & Kaup 1995, "Bayesian algorithms for change detection in
    image sequences"); gain compensation as in Lucas–Kanade with photometric
    parameters (Baker & Matthews 2004, "Lucas-Kanade 20 years on", §3).

    Examples
    --------
    >>> import numpy as np
    >>> from flowdir.field import FlowField
    >>> from flowdir import evaluate
    >>> a = evaluate.texture((96, 128), seed=2)
    >>> zero = FlowField(np.zeros(a.shape), np.zeros(a.shape))
    >>> ev = motion_mask(a, a, zero)
    >>> bool(ev.mask.any()), ev.share, ev.mask.shape
    (False, 0.0, (48, 64))
    >>> b = evaluate.fourier_shift(a, 3.0, 0.0)
    >>> right = FlowField(np.full(a.shape, 3.0), np.zeros(a.shape))
    >>> motion_mask(a, b, right).share > 0.9
    True
    """
    step = _check_step(step)
    if window < 1 or window % 2 == 0:
        raise FlowdirError(f"window must be an odd number of cells ≥ 1; got {window}")
    g0, g1 = _gray("frame0", frame0), _gray("frame1", frame1)
    if g0.shape != g1.shape:
        raise FlowdirError(f"frames differ in size: {g0.shape} vs {g1.shape}")
    f0, f1 = _down(g0, step), _down(g1, step)
    h, w = f0.shape
    fx, fy, valid = _flow_grid(flow, (h, w), step)

    return _evidence(
        f0,
        f1,
        fx,
        fy,
        valid,
        camera,
        step=step,
        noise=noise,
        window=window,
        threshold=threshold,
        explained=explained,
        min_flow=min_flow,
        grow=grow,
    )


def _evidence(
    f0: NDArray[np.float32],
    f1: NDArray[np.float32],
    fx: NDArray[np.float32],
    fy: NDArray[np.float32],
    valid: NDArray[np.bool_] | None,
    camera: Any,
    *,
    step: int,
    noise: float | None,
    window: int,
    threshold: float,
    explained: float,
    min_flow: float,
    grow: int,
) -> MotionEvidence:
    """:func:`motion_mask` on frames and flow already on the evidence grid."""
    h, w = f0.shape
    if camera is None:
        cx = cy = None
    elif isinstance(camera, CameraMotion):
        cx, cy = camera.flow((h, w), step)
        cx, cy = cx / np.float32(step), cy / np.float32(step)
    elif isinstance(camera, str):
        if camera != "translation":
            raise FlowdirError(
                f"camera must be a CameraMotion, (dx, dy), 'translation' or None; got {camera!r}"
            )
        cx, cy = _translation(f0, f1, fx, fy)
    else:
        tx, ty = camera
        cx, cy = np.float32(tx / step), np.float32(ty / step)

    bx, by = _base(h, w, 1)

    def warp(ux: Any, uy: Any) -> NDArray[np.float32]:
        return cv2.remap(f1, bx + ux, by + uy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    warped = warp(fx, fy)
    null = f1 if cx is None else warp(cx, cy)
    # The brightness map from whichever hypothesis aligns the frames better: fitted to
    # the flow's warp alone, a junk flow would make a still pair's map (and so every
    # residual) wrong; fitted to the null alone, a pan would.
    # A null residual already at the noise floor (the common still pair) settles it.
    best = None
    for align in (null, warped):
        g_, o_ = _fit_gain(f0, align)
        ref_ = f0 * np.float32(g_) + np.float32(o_)
        dn, df = null - ref_, warped - ref_
        sn = _trimmed_sigma(dn)
        s_ = sn if sn <= MIN_NOISE else min(sn, _trimmed_sigma(df))
        if best is None or s_ < best[0]:
            best = (s_, g_, o_, dn, df)
        if s_ <= MIN_NOISE:
            break
    est, gain, offset, d_null, d_flow = best
    if noise is None:
        noise = est
    sigma = max(float(noise), MIN_NOISE)

    box = (window, window)
    r_null = cv2.blur(np.abs(d_null), box)
    r_flow = cv2.blur(np.abs(d_flow), box)
    t = np.float32(threshold * sigma)
    ux = fx if cx is None else fx - cx
    uy = fy if cy is None else fy - cy
    mf = np.float32(min_flow / step)
    mask = (
        (r_null - r_flow > t)
        & (r_flow < np.float32(explained) * r_null)
        & (ux * ux + uy * uy > mf * mf)
    )
    if grow > 0 and mask.any():
        changed = r_null > t
        kernel = np.ones((3, 3), np.uint8)
        # Seeds of a single row or column of cells (sway along a static edge, a
        # re-coded block's rim) are opened away first: growth would spread them
        # along the edge.
        m8 = cv2.morphologyEx(mask.view(np.uint8), cv2.MORPH_OPEN, kernel)
        for _ in range(grow):
            m8 = cv2.dilate(m8, kernel) & changed.view(np.uint8)
        mask = m8.astype(bool)
    if valid is not None:
        mask &= valid
        n = max(int(valid.sum()), 1)
    else:
        n = mask.size
    moving = int(np.count_nonzero(mask))
    return MotionEvidence(
        mask=mask,
        step=step,
        noise=sigma,
        share=moving / n,
        area=float(moving * step * step),
        gain=gain,
        offset=offset,
        null_residual=r_null,
        flow_residual=r_flow,
    )


class Persistence:
    """Keeps moving cells that also moved, nearby, in the previous pairs.

    Compression flicker and one-pair glitches (a keyframe, a dropped frame) do not
    recur at one place; a moving object does, displaced by at most its speed. A cell
    survives pair t when it moves now and, for each of the ``pairs − 1`` previous
    pairs j, some cell within ``j · reach`` cells moved then. The first
    ``pairs − 1`` pairs of any motion are therefore not reported (latency).

    The per-pair verdict :attr:`moving` is True when the kept area reaches
    ``min_area`` px² of the full frame. The class also keeps a running noise σ
    (median of the last ``pairs``·4 per-pair values) for callers that want it.

    Parameters
    ----------
    pairs : int
        Consecutive pairs a motion must hold (1: no persistence).
    reach : int
        Cells (on the evidence grid) an object may move per pair and still count as
        the same motion; 4 cells at step 2 is 8 px per pair.
    min_area : float
        Least kept area (full-resolution px²) for the pair to count as moving: 100
        px² is a 10 × 10 px patch, a third of a 20 px wide object, four times an
        H.264 chroma block's footprint at half resolution.

    Examples
    --------
    >>> import numpy as np
    >>> gate = Persistence(pairs=2)
    >>> class E:  # any object with .mask, .step, .noise works
    ...     def __init__(self, m): self.mask, self.step, self.noise = m, 2, 1.0
    >>> blip = np.zeros((30, 40), bool); blip[10:20, 10:20] = True
    >>> bool(gate.update(E(blip)).any()), gate.moving   # first pair: not yet
    (False, False)
    >>> bool(gate.update(E(np.roll(blip, 2, 1))).sum() > 50), gate.moving
    (True, True)
    >>> bool(gate.update(E(np.zeros_like(blip))).any()), gate.moving
    (False, False)
    """

    def __init__(self, *, pairs: int = 2, reach: int = 4, min_area: float = 100.0) -> None:
        if pairs < 1:
            raise FlowdirError(f"pairs must be ≥ 1; got {pairs}")
        if reach < 0:
            raise FlowdirError(f"reach must be ≥ 0 cells; got {reach}")
        self.pairs, self.reach, self.min_area = pairs, reach, float(min_area)
        self._history: deque[NDArray[np.bool_]] = deque(maxlen=max(pairs - 1, 1))
        self._noise: deque[float] = deque(maxlen=4 * pairs)
        self.kept: NDArray[np.bool_] | None = None
        self.area = 0.0
        self.moving = False

    @property
    def noise(self) -> float | None:
        """Median of the recent per-pair noise σ (gray levels), None before any pair."""
        return float(np.median(self._noise)) if self._noise else None

    def reset(self) -> None:
        """Forget the history (a cut, a seek)."""
        self._history.clear()
        self._noise.clear()
        self.kept, self.area, self.moving = None, 0.0, False

    def update(self, evidence: MotionEvidence) -> NDArray[np.bool_]:
        """Add one pair's evidence; returns the kept mask (same grid) and sets
        :attr:`kept`, :attr:`area` (px² of the full frame) and :attr:`moving`."""
        raw = np.asarray(evidence.mask, bool)
        self._noise.append(float(evidence.noise))
        kept = raw.copy()
        if self.pairs > 1:
            if len(self._history) < self.pairs - 1 or any(
                m.shape != raw.shape for m in self._history
            ):
                kept[:] = False
            else:
                for j, past in enumerate(reversed(self._history), start=1):
                    if not kept.any():
                        break
                    r = j * self.reach
                    near = (
                        cv2.dilate(past.view(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8))
                        if r
                        else past.view(np.uint8)
                    )
                    kept &= near.astype(bool)
            self._history.append(raw)
        step = int(getattr(evidence, "step", 1))
        self.kept = kept
        self.area = float(np.count_nonzero(kept) * step * step)
        self.moving = self.area >= self.min_area
        return kept


# --- whose motion is the camera's ------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SceneMotion:
    """What :func:`scene_motion` decided for one pair.

    Attributes
    ----------
    evidence : MotionEvidence
        The moving cells, relative to the background's motion (the camera null).
    camera : CameraMotion or None
        The background's motion with ``kind`` ("still" for a fixed camera, with its
        small sway as the matrix), ``ambiguous`` and ``background_share``; None
        when no camera model was asked for (``camera=None``: a fixed camera is
        assumed, its sway still taken out of the evidence).
    still_share : float
        Share of textured cells whose flow is near zero (below ``still_flow``).
    """

    evidence: MotionEvidence
    camera: CameraMotion | None
    still_share: float


def _sway(
    f0: NDArray[np.float32],
    f1: NDArray[np.float32],
    fx: NDArray,
    fy: NDArray,
    keep: NDArray[np.bool_],
    k: int = 3,
) -> NDArray[np.float64]:
    """Affine motion (2 × 3, cells) frame0 → frame1 of the cells ``keep`` (the still
    background), refined on the frames by robust Gauss–Newton from their median flow.

    A camera that sways is not a pure translation: a slight roll or zoom moves the
    corners by a fraction of a pixel the other way, enough for a static high-contrast
    edge to "move" under a translation null (the car park's alerts at 0.16 s, 28.7 s).
    """
    h, w = f0.shape
    m = np.zeros((2, 3))
    inner = (slice(2, h - 2, k), slice(2, w - 2, k))
    sel = keep[inner]
    a = ((f0[2:-2:k, 3:-1:k] - f0[2:-2:k, 1:-3:k]) * np.float32(0.5))[sel]
    b = ((f0[3:-1:k, 2:-2:k] - f0[1:-3:k, 2:-2:k]) * np.float32(0.5))[sel]
    if a.size < 24:
        return m
    m[0, 2] = float(np.median(fx[inner][sel]))
    m[1, 2] = float(np.median(fy[inner][sel]))
    bx, by = _base(h, w, 1)
    px, py = bx[inner][sel], by[inner][sel]
    cx, cy = (w - 1) / 2, (h - 1) / 2
    xc, yc = (px - cx) / w, (py - cy) / w  # centred, scaled: a well-conditioned system
    ref = f0[inner][sel]
    jac = np.stack([a, a * xc, a * yc, b, b * xc, b * yc], 1).astype(np.float64)
    p = np.array([m[0, 2], 0.0, 0.0, m[1, 2], 0.0, 0.0])  # about the centre, per width
    for _ in range(3):
        ux = p[0] + p[1] * xc + p[2] * yc
        uy = p[3] + p[4] * xc + p[5] * yc
        wf = cv2.remap(
            f1,
            (px + ux).astype(np.float32).reshape(1, -1),
            (py + uy).astype(np.float32).reshape(1, -1),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).ravel()
        r = wf - ref
        r -= np.float32(np.median(r))
        ok = np.abs(r) <= max(3.0 * _trimmed_sigma(r), 1.0)
        hm, jr = _gram(jac[ok], r[ok].astype(np.float64))
        if np.trace(hm) < 1.0 or np.linalg.cond(hm) > 1e8:
            break
        d = np.linalg.solve(hm, -jr)
        p += d
        if abs(d[0]) + abs(d[3]) < 0.01:
            break
    # back to x' = A x + t in cells: u = p0 + p1 (x − cx)/w + p2 (y − cy)/w
    m[0] = [p[1] / w, p[2] / w, p[0] - (p[1] * cx + p[2] * cy) / w]
    m[1] = [p[4] / w, p[5] / w, p[3] - (p[4] * cx + p[5] * cy) / w]
    return m


def _expansion(
    fx: NDArray, fy: NDArray, cells: NDArray[np.bool_], k: int = 2
) -> tuple[int, float] | None:
    """Whether the moving cells' flow radiates from one point in (or near) the frame:
    (+1 outward / −1 inward, the magnitude-weighted share of radial cells), or None.

    A camera moving along its axis makes every static point move along the line
    from the focus of expansion (FOE), by an amount that depends on its depth: no
    affine model fits a dashcam's flow, but the directions still meet at the FOE.
    The FOE is the least-squares point nearest every cell's flow line; parallel
    flows (a pan, a car crossing the view) leave it undefined: None. A cell is
    radial when its flow is within 30° of the FOE → cell direction (or its
    opposite); the cells must lie around the FOE (4 of 8 octants: below a horizon will do).
    """
    h, w = fx.shape
    sel = cells[::k, ::k]
    if np.count_nonzero(sel) < 50:
        return None
    ys, xs = np.nonzero(sel)
    xs, ys = (xs * k).astype(np.float64), (ys * k).astype(np.float64)
    u, v = fx[::k, ::k][sel].astype(np.float64), fy[::k, ::k][sel].astype(np.float64)
    mag = np.hypot(u, v)
    nx, ny = -v / mag, u / mag
    wgt = mag
    wx, wy = wgt * nx, wgt * ny
    a = np.array([[_dot(wx, nx), _dot(wx, ny)], [_dot(wx, ny), _dot(wy, ny)]])
    c = nx * xs + ny * ys
    rhs = np.array([_dot(wx, c), _dot(wy, c)])
    ev = np.linalg.eigvalsh(a)
    if ev[0] < 0.05 * ev[1]:
        return None
    foe = np.linalg.solve(a, rhs)
    if not (-0.25 * w <= foe[0] <= 1.25 * w and -0.25 * h <= foe[1] <= 1.25 * h):
        return None
    rx, ry = xs - foe[0], ys - foe[1]
    rr = np.hypot(rx, ry)
    ok = rr > 2
    cos = (u * rx + v * ry)[ok] / (mag[ok] * rr[ok])
    wm = mag[ok]
    tot = float(wm.sum())
    out = float(wm[cos > 0.866].sum()) / tot
    inw = float(wm[cos < -0.866].sum()) / tot
    octant = ((np.arctan2(ry[ok], rx[ok]) + np.pi) / (np.pi / 4)).astype(int) % 8
    cover = np.bincount(octant, minlength=8) >= max(3, 0.02 * octant.size)
    if cover.sum() < 4:
        return None
    share, sign = (out, 1) if out >= inw else (inw, -1)
    return (sign, share) if share >= 0.6 else None


def _spread(cells: NDArray[np.bool_]) -> bool:
    """Whether ``cells`` lie around the frame: in at least 3 of its 4 quadrants (each
    with ≥ 0.5 % of its cells), as a still background around a big mover does; a
    static overlay (a logo, a timestamp) over a pan sits in one place."""
    h, w = cells.shape
    qs = [cells[: h // 2, : w // 2], cells[: h // 2, w // 2 :], cells[h // 2 :, : w // 2]]
    qs.append(cells[h // 2 :, w // 2 :])
    return sum(float(q.mean()) >= 0.005 for q in qs if q.size) >= 3


def _camera_from(
    m_cells: NDArray[np.float64], step: int, full: tuple[int, int], kind: str, **kw: Any
) -> CameraMotion:
    """A CameraMotion (full-resolution pixels) from a 2 × 3 displacement matrix in cells."""
    m = np.eye(3)
    m[:2, :2] += m_cells[:, :2]
    m[:2, 2] = m_cells[:, 2] * step
    fh, fw = full
    c = np.array([(fw - 1) / 2, (fh - 1) / 2, 1.0])
    pc = m @ c
    dx, dy = float(pc[0] - c[0]), float(pc[1] - c[1])
    return CameraMotion(
        model="affine",
        matrix=m.tolist(),
        dx=dx,
        dy=dy,
        speed=math.nan,  # filled by the caller, who knows dt and the reference
        direction=math.nan,
        rotation=float(_motion.direction(m[0, 0], m[1, 0])),
        scale=float(math.sqrt(abs(np.linalg.det(m[:2, :2])))),
        inlier_fraction=math.nan,
        kind=kind,
        **kw,
    )


def scene_motion(
    frame0: Any,
    frame1: Any,
    flow: FlowField | NDArray,
    *,
    camera: str | None = "affine",
    step: int = 2,
    noise: float | None = None,
    still_flow: float = 1.0,
    still_band: tuple[float, float] = (0.15, 0.35),
    min_inliers: float = 0.5,
    reference: str = "right-ccw",
    **mask_options: Any,
) -> SceneMotion:
    """Which motion is the camera's (the background's), and what moves relative to it.

    The camera's motion is the *background's*, not the majority's: a car filling
    60 % of a fixed camera's view is an object, not a pan. Per pair:

    1. Textured cells (gradient ≥ 3 gray levels per cell, valid flow) whose flow is
       below ``still_flow`` px per pair are the *still* candidates; ``still_share``
       is their share of the textured cells.
    2. ``still_share`` ≥ ``still_band[1]``, and no global model (below) explains
       the still cells as part of a larger motion: the camera is **still**. Its
       sway, an affine motion fitted on the still cells on the frames themselves
       (:func:`_sway`, sub-pixel), is the null.
    3. Otherwise (``camera`` given) the global motion is fitted with RANSAC on the
       textured cells (:func:`flowdir.field._fit_camera`, the same fit
       :meth:`FlowField.statistics` uses) and classified
       (:func:`flowdir.field.classify_camera`): "pan", "forward" (a dashcam:
       expansion about a focus, whose still centre does not make it a still
       camera because the expansion model explains those cells too),
       "backward", "rotation", "complex". A fit whose inliers cover most still
       cells and most textured cells wins over "still".
    4. ``ambiguous`` is set, instead of guessing, when ``still_share`` lies in
       ``still_band``, or the RANSAC inliers are fewer than ``min_inliers`` of the
       textured cells while few cells are still.

    The evidence is :func:`motion_mask` relative to that null, computed once.

    Parameters
    ----------
    frame0, frame1, flow
        As for :func:`motion_mask` (flow in px per pair, full resolution).
    camera : {"affine", "homography"} or None
        The model fitted when the camera may move; None: a fixed camera is
        assumed (only its sway is taken out) and ``.camera`` is None.
    step : {1, 2, 4}
        Evidence grid step (px of the full frame).
    noise : float, optional
        Noise σ for :func:`motion_mask` (default: estimated per pair).
    still_flow : float
        Flow length (px per pair, full resolution) below which a cell is "still".
    still_band : (low, high)
        Still shares between these make the split ambiguous; at or above ``high``
        the camera is still, below ``low`` it moves.
    min_inliers : float
        Least RANSAC inlier share (of textured cells) for a confident moving camera.
    reference : str
        Reference of the camera's ``direction``.
    **mask_options
        Passed to :func:`motion_mask` (``threshold``, ``window``, ``grow`` …).

    Returns
    -------
    SceneMotion

    Examples
    --------
    >>> import numpy as np
    >>> from flowdir.field import FlowField
    >>> from flowdir import evaluate
    >>> a = evaluate.texture((96, 128), seed=2)
    >>> zero = FlowField(np.zeros(a.shape), np.zeros(a.shape))
    >>> sm = scene_motion(a, a, zero)
    >>> sm.camera.kind, sm.camera.ambiguous, bool(sm.evidence.mask.any())
    ('still', False, False)
    """
    step = _check_step(step)
    if camera is not None:
        camera = _motion._choice("camera", camera, ("affine", "homography"))
    g0, g1 = _gray("frame0", frame0), _gray("frame1", frame1)
    if g0.shape != g1.shape:
        raise FlowdirError(f"frames differ in size: {g0.shape} vs {g1.shape}")
    f0, f1 = _down_cached(g0, step), _down_cached(g1, step)
    h, w = f0.shape
    fx, fy, valid = _flow_grid(flow, (h, w), step)
    dt = flow.dt if isinstance(flow, FlowField) else None

    gxx = np.zeros((h, w), np.float32)
    gxx[:, 1:-1] = (f0[:, 2:] - f0[:, :-2]) * np.float32(0.5)
    gyy = np.zeros((h, w), np.float32)
    gyy[1:-1] = (f0[2:] - f0[:-2]) * np.float32(0.5)
    textured = gxx * gxx + gyy * gyy >= np.float32(9.0)
    if valid is not None:
        textured &= valid
    n_tex = int(np.count_nonzero(textured))
    sf = np.float32(still_flow / step)
    near = (fx * fx + fy * fy < sf * sf) & textured
    share = float(np.count_nonzero(near)) / n_tex if n_tex else 1.0

    lo, hi = still_band
    kind, ambiguous, moving_cam, support = "still", False, False, share
    fitted: CameraMotion | None = None

    def fit() -> CameraMotion | None:
        kk = 2 if h * w > 4000 else 1
        return _fit_camera(
            fx[::kk, ::kk] * step,
            fy[::kk, ::kk] * step,
            textured[::kk, ::kk],
            camera,  # type: ignore[arg-type]
            max(2.0 * still_flow, 1.0),
            reference,
            "deg",
            dt,
            step * kk,
            g0.shape,
        )

    if camera is not None and n_tex >= 24 and share < 0.6:
        # 1. a camera moving along its axis: flow radiating from a focus in the frame
        radial = _expansion(fx, fy, textured & ~near)
        if radial is not None and (share < hi or radial[1] >= 0.85):
            moving_cam = True
            kind = "forward" if radial[0] > 0 else "backward"
            ambiguous = radial[1] < 0.7
            fitted = fit()
            moving_cam = fitted is not None
            support = fitted.inlier_fraction if fitted is not None else share
        else:
            # 2. one global motion (RANSAC) against the still background
            fitted = fit()
            inl = math.nan if fitted is None else fitted.inlier_fraction
            spread = _spread(near)
            if fitted is None or fitted.kind == "still":
                ambiguous = share < lo and fitted is None
            elif share >= hi:
                # still background holds; a rival of similar support makes it a split
                ambiguous = inl >= 0.5 * share
            elif share >= lo or (share >= 0.5 * lo and spread):
                # little still, but around the frame (a car filling the view): a fixed
                # camera whose background the mover hides; said to be unsure
                ambiguous = True
                if not spread and inl >= share + 0.3:
                    moving_cam, kind, support = True, fitted.kind, inl
            else:
                moving_cam, kind, support = True, fitted.kind, inl
                ambiguous = inl < min_inliers

    if moving_cam:
        cam = CameraMotion(
            **{
                **fitted.__dict__,
                "kind": kind,
                "ambiguous": bool(ambiguous),
                "background_share": support,
            }
        )
        null: Any = cam
    else:
        # (every 3rd cell: sampling the sway sparser, every 4th, left 131 moving cells
        # on a still car-park pair)
        m = _sway(f0, f1, fx, fy, near)
        cam = _camera_from(
            m, step, g0.shape, "still", ambiguous=bool(ambiguous), background_share=share
        )
        if float(np.abs(m[:, :2]).max()) * max(h, w) < 0.05:
            null = (float(m[0, 2]) * step, float(m[1, 2]) * step)  # a translation: cheaper
        else:
            null = cam
        spd, ang, _ = _motion.polar(
            cam.dx, cam.dy, dt=dt, reference=reference, noise_floor=still_flow
        )
        cam = CameraMotion(
            **{
                **cam.__dict__,
                "speed": float(spd),
                "direction": float(ang),
                "inlier_fraction": share,
            }
        )
    opts = {"window": 5, "threshold": 2.0, "explained": 0.5, "min_flow": 0.25, "grow": 2}
    unknown = set(mask_options) - set(opts)
    if unknown:
        raise FlowdirError(f"scene_motion: unknown option(s) {', '.join(sorted(unknown))}")
    opts.update(mask_options)
    if opts["window"] < 1 or opts["window"] % 2 == 0:
        raise FlowdirError(f"window must be an odd number of cells ≥ 1; got {opts['window']}")
    ev = _evidence(f0, f1, fx, fy, valid, null, step=step, noise=noise, **opts)
    return SceneMotion(evidence=ev, camera=cam if camera is not None else None, still_share=share)
