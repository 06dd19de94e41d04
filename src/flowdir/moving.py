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

A mover not much larger than two DIS patches (16 × 16 px for ``fast``) gets a flow
averaged with its background, which explains nothing: a blob of cells that pass 1
but not 2 gets its own displacement instead (a masked match of its changed cells,
frame 0 into frame 1 and back; :func:`flowdir._cells._local_movers`), and its cells
move where that one displacement passes 2 and 3 (at least 1 px per pair from the
null). At most a few blobs per pair, none cut by the frame's edge; a still pair has
none.

Both residuals are local means of |frame1(x + d) − g(frame0(x))| over a small
window, on half-resolution copies of the frames; ``g`` is a gain and offset fitted
between the aligned frames, so an auto-exposure step or a keyframe brightness
pulse changes nothing. The noise is estimated per pair from the frames (a trimmed
RMS of the residual, robust to H.264's mostly-zero differences), never from the
flow. :class:`Persistence` then keeps only what holds over consecutive pairs, so
compression flicker, which does not recur at one place, is dropped.

Whole-frame uniform motion (camera sway, a pan) is *camera* motion: pass it as
``camera`` (a :class:`flowdir.camera.CameraMotion`, a ``(dx, dy)`` translation, or
``"translation"`` to take the median flow) and only motion relative to it counts.
Without ``camera`` a panning camera makes every textured pixel move, as it should.
:func:`scene_motion` decides the camera per pair (:mod:`flowdir.camera` holds that
decision and its fits) and returns the evidence relative to it.

Holds :class:`MotionEvidence`, :func:`motion_mask`, :func:`frame_noise`,
:class:`Persistence`, :class:`SceneMotion` and :func:`scene_motion`. Flows are in
px per pair at full resolution, image axes (x right, y down); the evidence grid's
cells are ``step`` px; noise σ in gray levels. :data:`MIN_NOISE` is re-exported
from :mod:`flowdir._cells`.
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict, deque
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from . import motion as _motion
from ._cells import (
    MIN_NOISE,
    FlowGrid,
    _base,
    _flow_tests,
    _framed,
    _local_movers,
    _mean32,
    _scratch,
    _trimmed_sigma,
    _trimmed_sigma_of,
)
from .camera import CameraMotion, _decide, _translation
from .estimators._frames import pyr_down
from .field import FlowField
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
        the flow, both after the brightness map. The flow's is computed only in the
        box around the cells whose null residual exceeds the threshold (no other
        cell can move) and is NaN outside it.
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


_KERNEL = np.ones((3, 3), np.uint8)

_REDUCED: OrderedDict[tuple[int, int], tuple[weakref.ref, NDArray[np.float32]]] = OrderedDict()
_REDUCED_LOCK = threading.Lock()
_REDUCED_SIZE = 6


def _reduced(img: NDArray, step: int) -> NDArray[np.float32]:
    """:func:`_down` of a frame, once per read-only uint8 frame.

    A video frame is the second frame of pair k and the first of pair k + 1, and the
    video sources hand it on read-only: its half-resolution copy is the estimators'
    (:func:`flowdir.estimators._frames.pyr_down`, which ``fast`` has already made for
    its DIS), and its float32 copy is kept here for the next pair (the last
    :data:`_REDUCED_SIZE`, held by a weak reference to the frame, so an id reused by a
    new array never matches). A writeable array may change: reduced afresh.
    """
    if img.dtype != np.uint8 or step == 1 or img.flags.writeable:
        return _down(img, step)
    key = (id(img), step)
    with _REDUCED_LOCK:
        hit = _REDUCED.get(key)
        if hit is not None and hit[0]() is img:
            return hit[1]
    small = pyr_down(img)
    out = _down(small, step // 2)
    out.flags.writeable = False
    with _REDUCED_LOCK:
        _REDUCED[key] = (weakref.ref(img), out)
        while len(_REDUCED) > _REDUCED_SIZE:
            _REDUCED.popitem(last=False)
    return out


def _fit_gain(x: NDArray[np.float32], y: NDArray[np.float32]) -> tuple[float, float]:
    """Robust least squares y ≈ g·x + o of two samples (1-D; two passes, outliers out).

    The float32 arithmetic of ``xs.var()``, ``xs.mean()`` and ``ys.mean()``, each
    computed once (:func:`flowdir._cells._mean32`: ``mean()`` bit for bit)."""
    keep = None
    g, o = 1.0, 0.0
    for it in range(2):
        xs, ys = (x, y) if keep is None else (x[keep], y[keep])
        if xs.size < 16:
            break
        mx = _mean32(xs)
        dx = xs - mx
        vx = _mean32(np.multiply(dx, dx))  # xs.var(), operation for operation
        if vx < 1.0:  # a flat frame: only the offset is defined
            g, o = 1.0, float(np.median(ys - xs))
        else:
            my = _mean32(ys)
            dx *= ys - my
            g = float(_mean32(dx) / vx)
            g = min(max(g, 0.5), 2.0)
            o = float(my - g * mx)
        if it == 1:
            break  # (the second pass's outliers would go unused)
        r = x * g
        r += o
        np.subtract(y, r, out=r)
        np.abs(r, out=r)
        keep = r <= max(4.0 * float(_mean32(r)), 2.0)
    return g, o


def _gain_sample(f: NDArray) -> NDArray[np.float32]:
    """The cells :func:`_fit_gain` reads: every 5th each way."""
    return np.ascontiguousarray(f[::5, ::5], np.float32).ravel()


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
    g, o = _fit_gain(_gain_sample(f0), _gain_sample(f1))
    return max(_trimmed_sigma(f1 - (np.float32(g) * f0 + np.float32(o))), MIN_NOISE)


def _check_step(step: int) -> int:
    if step not in (1, 2, 4):
        raise FlowdirError(f"step must be 1, 2 or 4; got {step}")
    return step


def _check_window(window: int) -> None:
    if window < 1 or window % 2 == 0:
        raise FlowdirError(f"window must be an odd number of cells ≥ 1; got {window}")


def _on_grid(
    frame0: Any, frame1: Any, flow: FlowField | NDArray, step: int, down: Any
) -> tuple[tuple[int, int], NDArray[np.float32], NDArray[np.float32], FlowGrid]:
    """The frames in gray (same size required) brought ``down`` to the evidence grid of
    ``step``, and the flow read on that grid: (full-size shape, f0, f1, grid)."""
    g0, g1 = _gray("frame0", frame0), _gray("frame1", frame1)
    if g0.shape != g1.shape:
        raise FlowdirError(f"frames differ in size: {g0.shape} vs {g1.shape}")
    f0, f1 = down(g0, step), down(g1, step)
    if isinstance(flow, FlowField):
        dx, dy, valid = flow.dx, flow.dy, flow.valid
    else:
        arr = np.asarray(flow)
        if arr.ndim != 3 or arr.shape[2] != 2:
            raise FlowdirError(f"flow must be a FlowField or (H, W, 2); got {arr.shape}")
        dx, dy, valid = arr[..., 0], arr[..., 1], None
    try:
        grid = FlowGrid(dx, dy, valid, f0.shape, step)
    except ValueError as exc:
        raise FlowdirError(str(exc)) from None
    return g0.shape, f0, f1, grid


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
    _check_window(window)
    _, f0, f1, grid = _on_grid(frame0, frame1, flow, step, _down)
    return _evidence(
        f0,
        f1,
        grid,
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
    grid: FlowGrid,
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
    """:func:`motion_mask` on frames and flow already on the evidence grid.

    The brightness map is chosen on the sampled cells that :func:`_fit_gain` and
    :func:`_trimmed_sigma` read (the values a full-grid pass gives them there), so
    only the chosen map's residuals are made at full grid size, and the flow's only
    where a cell may move.
    """
    h, w = f0.shape
    cx, cy = _null_motion(camera, f0, f1, grid, step)
    bx, by = _base(h, w, 1)
    # (cv2.remap by the null's displacement, as the flow's warp: cv2.warpAffine would
    # take a quarter of the time, but it rounds the sample positions differently, and
    # the null residual is what the object cells and the noise σ are read from)
    if cx is None:
        null = f1
    else:
        mx = np.add(bx, cx, out=_scratch(0, (h, w)))
        my = np.add(by, cy, out=_scratch(1, (h, w)))
        null = cv2.remap(
            f1, mx, my, cv2.INTER_LINEAR, dst=_scratch(2, (h, w)), borderMode=cv2.BORDER_REPLICATE
        )

    def warp(y0: int, y1: int, x0: int, x1: int, k: int = 1) -> tuple[NDArray, NDArray, Any]:
        """frame 1 warped back by the flow on cells [y0, y1) × [x0, x1), every k-th."""
        fx, fy, v = grid.window(y0, y1, x0, x1, k)
        sl = (slice(y0, y1, k), slice(x0, x1, k))
        mx, my = bx[sl] + fx, by[sl] + fy
        return cv2.remap(f1, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), (fx, fy), v

    # The brightness map from whichever hypothesis aligns the frames better: fitted to
    # the flow's warp alone, a junk flow would make a still pair's map (and so every
    # residual) wrong; fitted to the null alone, a pan would.
    # A null residual already at the noise floor (the common still pair) settles it.
    # Both are judged on the cells _fit_gain (every 5th) and _trimmed_sigma (every
    # 4th) read, warped there alone: the values a full-grid warp has at those cells.
    x5 = _gain_sample(f0)
    f0s, nulls = f0[::4, ::4], null[::4, ::4]
    warps = None
    best = None
    for hyp in (0, 1):
        align5 = _gain_sample(null) if hyp == 0 else warp(0, h, 0, w, 5)[0].ravel()
        g_, o_ = _fit_gain(x5, align5)
        ref_ = f0s * np.float32(g_) + np.float32(o_)
        sn = _trimmed_sigma_of(nulls - ref_)
        if sn <= MIN_NOISE:
            s_ = sn
        else:
            if warps is None:
                warps = warp(0, h, 0, w, 4)[0]
            s_ = min(sn, _trimmed_sigma_of(warps - ref_))
        if best is None or s_ < best[0]:
            best = (s_, g_, o_)
        if s_ <= MIN_NOISE:
            break
    est, gain, offset = best
    if noise is None:
        noise = est
    sigma = max(float(noise), MIN_NOISE)

    ref = np.multiply(f0, np.float32(gain), out=_scratch(3, (h, w)))
    ref += np.float32(offset)
    box = (window, window)
    r_null = cv2.blur(cv2.absdiff(null, ref, dst=_scratch(0, (h, w))), box)
    t = np.float32(threshold * sigma)
    # A cell moves only where the null residual exceeds t (the first test, r_flow ≥ 0):
    # the flow's warp and residual are made in the box of those cells alone (a still
    # pair has none), plus the blur's reach so that they are the full grid's values.
    # (In place, in this thread's scratch arrays: the same arithmetic, no temporaries.)
    changed = r_null > t
    mask = np.zeros((h, w), bool)
    r_flow = None
    x, y, bw, bh = cv2.boundingRect(changed.view(np.uint8))
    if bw and bh:
        rr = window // 2
        y0, y1, x0, x1 = max(y - rr, 0), min(y + bh + rr, h), max(x - rr, 0), min(x + bw + rr, w)
        outer = (slice(y0, y1), slice(x0, x1))
        shape = (y1 - y0, x1 - x0)
        fx, fy, _ = grid.window(y0, y1, x0, x1)
        mx = np.add(bx[outer], fx, out=_scratch(0, shape))
        my = np.add(by[outer], fy, out=_scratch(1, shape))
        wf = cv2.remap(
            f1, mx, my, cv2.INTER_LINEAR, dst=_scratch(2, shape), borderMode=cv2.BORDER_REPLICATE
        )
        rf = cv2.blur(cv2.absdiff(wf, ref[outer], dst=_scratch(0, shape)), box)
        inner = (slice(y - y0, y - y0 + bh), slice(x - x0, x - x0 + bw))
        sl = (slice(y, y + bh), slice(x, x + bw))
        if shape == (h, w):
            r_flow = rf
        else:
            r_flow = _framed(rf[inner], (h, w), sl)
        rf, fx, fy, rn = rf[inner], fx[inner], fy[inner], r_null[sl]
        cells = (bh, bw)
        a = np.subtract(rn, rf, out=_scratch(0, cells))
        m = np.greater(a, t, out=mask[sl])
        _flow_tests(m, rf, rn, fx, fy, cx, cy, sl, explained, np.float32(min_flow / step))
    if r_flow is None:
        r_flow = np.full((h, w), np.nan, np.float32)
    if bw and bh:
        _local_movers(changed, mask, ref, f1, r_null, t, cx, cy, (x, y, bw, bh), window, explained)
    if grow > 0 and mask.any():
        kernel = _KERNEL
        # Seeds of a single row or column of cells (sway along a static edge, a
        # re-coded block's rim) are opened away first: growth would spread them
        # along the edge.
        m8 = cv2.morphologyEx(mask.view(np.uint8), cv2.MORPH_OPEN, kernel)
        for _ in range(grow):
            m8 = cv2.dilate(m8, kernel) & changed.view(np.uint8)
        mask = m8.view(bool)  # 0 or 1: a bool view, no copy
    valid = grid.valid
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


def _null_motion(
    camera: Any, f0: NDArray, f1: NDArray, grid: FlowGrid, step: int
) -> tuple[Any, Any]:
    """The null motion's displacement on the evidence grid (cells per pair): scalars
    for a translation, per-cell arrays for a camera model, (None, None) for none."""
    h, w = f0.shape
    if camera is None:
        return None, None
    if isinstance(camera, CameraMotion):
        parts = camera._affine_parts((h, w), step)
        if parts is None:
            cx, cy = camera.flow((h, w), step)  # fresh arrays: divided in place
        else:  # camera.flow's sums, in this thread's scratch arrays (no page faults)
            cx = np.add(parts[0], parts[1], out=_scratch(5, (h, w)))
            cy = np.add(parts[2], parts[3], out=_scratch(6, (h, w)))
        cx /= np.float32(step)
        cy /= np.float32(step)
        return cx, cy
    if isinstance(camera, str):
        if camera != "translation":
            raise FlowdirError(
                f"camera must be a CameraMotion, (dx, dy), 'translation' or None; got {camera!r}"
            )
        return _translation(f0, f1, grid)
    tx, ty = camera
    return np.float32(tx / step), np.float32(ty / step)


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
       (:func:`flowdir.camera._sway`, sub-pixel), is the null.
    3. Otherwise (``camera`` given) the global motion is fitted with RANSAC on the
       textured cells (:func:`flowdir.camera._fit_camera`, the same fit
       :meth:`FlowField.statistics` uses) and classified
       (:func:`flowdir.camera.classify_camera`): "pan", "forward" (a dashcam:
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
    full, f0, f1, grid = _on_grid(frame0, frame1, flow, step, _reduced)
    dt = flow.dt if isinstance(flow, FlowField) else None

    cam, null, share = _decide(
        f0,
        f1,
        grid,
        camera,
        step,
        full,
        dt,
        still_flow=still_flow,
        still_band=still_band,
        min_inliers=min_inliers,
        reference=reference,
    )
    opts = {"window": 5, "threshold": 2.0, "explained": 0.5, "min_flow": 0.25, "grow": 2}
    unknown = set(mask_options) - set(opts)
    if unknown:
        raise FlowdirError(f"scene_motion: unknown option(s) {', '.join(sorted(unknown))}")
    opts.update(mask_options)
    _check_window(opts["window"])
    ev = _evidence(f0, f1, grid, null, step=step, noise=noise, **opts)
    return SceneMotion(evidence=ev, camera=cam if camera is not None else None, still_share=share)
