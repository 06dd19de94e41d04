"""Pipeline stages around an estimator: upsampling, variational refinement, weighted median.

The presets are built from these. Flows are (H, W, 2) float32 (dx, dy) in pixels,
dx right and dy **down**; frames are 8-bit gray.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
from numpy.typing import NDArray

from ..motion import FlowdirError
from ._frames import pyr_down
from .opencv import Flow, cached, call_opencv

__all__ = ["halved", "residual", "upsampled", "variational_refinement", "weighted_median"]

Solver = Callable[[NDArray[np.uint8], NDArray[np.uint8]], Flow]


@functools.cache
def _pool() -> ThreadPoolExecutor:
    # OpenCV releases the GIL: the two flow components' weighted medians run side by side.
    return ThreadPoolExecutor(max(2, os.cpu_count() or 2), thread_name_prefix="flowdir-median")


def upsampled(solver: Solver, frame0: NDArray, frame1: NDArray, scale: float) -> Flow:
    """``solver`` run on the frames enlarged by ``scale``, its flow brought back.

    A finer grid lets a variational solver resolve thin structures and sub-pixel
    motion better; the flow is area-averaged down and its vectors divided by ``scale``.
    """
    if scale == 1.0:
        return solver(frame0, frame1)
    if not 1.0 <= scale <= 4.0:
        raise FlowdirError(f"upscale must be in [1, 4]; got {scale}")
    h, w = frame0.shape[:2]
    size = (round(w * scale), round(h * scale))
    big = solver(
        cv2.resize(frame0, size, interpolation=cv2.INTER_LINEAR),
        cv2.resize(frame1, size, interpolation=cv2.INTER_LINEAR),
    )
    flow = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    flow[..., 0] *= w / size[0]
    flow[..., 1] *= h / size[1]
    return flow


def halved(solver: Solver, frame0: NDArray, frame1: NDArray) -> Flow:
    """``solver`` run on half-resolution copies of the frames, its flow brought back.

    The copies come from :func:`cv2.pyrDown` (a 5-tap Gaussian, then every second
    pixel): the low-pass a plain decimation lacks, without which fine texture aliases
    into false matches. The flow is resized bilinearly and its vectors scaled to px of
    the full frames.

    Returns
    -------
    ndarray of float32, shape (H, W, 2)
        (dx, dy) in px of the full frames. For an exact halving it is the (H, W, 2) view
        of a (2, H, W) buffer (each component contiguous), and the solver's own array
        (when it owns its data) has been scaled in place: solvers return a new array.
    """
    h, w = frame0.shape[:2]
    # a read-only video frame's copy is made once for the two pairs it belongs to
    small = solver(pyr_down(frame0), pyr_down(frame1))
    sx, sy = w / small.shape[1], h / small.shape[0]
    if sx == sy == 2.0:
        # ×2 is exact and bilinear weights are linear: the half-size flow is scaled
        # first, a quarter of the work. Each component is resized straight into its
        # plane of one (2, H, W) buffer, and the (H, W, 2) view of it is returned:
        # FlowField's dx, dy are then those planes, not de-interleaved copies (on
        # 584×388 frames 0.9 ms less per pair, one 1.8 MB buffer instead of three).
        # The single-channel resize differs from the two-channel one by ≤ 2e-6 px.
        # in place when the solver's array owns its data (DIS returns a new one per call)
        half = small if small.flags.owndata and small.flags.writeable else small.copy()
        half *= np.float32(2)
        out = np.empty((2, h, w), np.float32)
        for c in range(2):
            cv2.resize(half[..., c], (w, h), dst=out[c], interpolation=cv2.INTER_LINEAR)
        return out.transpose(1, 2, 0)
    flow = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    flow[..., 0] *= sx
    flow[..., 1] *= sy
    return flow


def weighted_median(
    frame: NDArray[np.uint8],
    flow: Flow,
    *,
    radius: int = 7,
    sigma: float = 10.0,
    threshold: float | None = None,
    frame1: NDArray[np.uint8] | None = None,
    trust: float | None = None,
) -> Flow:
    """Each flow component replaced by its image-guided weighted median (Zhang et al. 2014).

    Weights fall off with the gray-level difference to the centre pixel (σ in gray
    levels) over a (2·radius + 1)² window, so outliers go while motion edges that
    follow image edges stay: the non-local term of Sun, Roth & Black (2010).

    With ``threshold`` (px), a pixel takes the median only where it moves the vector
    by more than that: an outlier filter. OpenCV's median works on quantised values,
    which otherwise shows as error on smoothly varying flow (rotation, zoom).

    With ``frame1`` and ``trust``, pixels whose warping residual (:func:`residual`) is
    above ``trust`` times its median over the frame (and above 2 gray levels) do not
    vote: occluded and mismatched vectors, the ones most likely wrong, no longer pull
    their neighbours' medians.
    """
    if radius < 1:
        raise FlowdirError(f"weighted median radius must be ≥ 1 px; got {radius}")
    if frame.dtype != np.uint8 or frame.ndim != 2:
        raise FlowdirError(
            f"weighted median: frame must be 8-bit gray; got {frame.dtype} {frame.shape}"
        )
    mask = None
    if trust is not None:
        if frame1 is None:
            raise FlowdirError("weighted median: trust needs frame1")
        r = residual(frame, frame1, flow)
        # 2 gray levels is about what 8-bit rounding and bilinear resampling leave on a
        # right vector. Without this floor a still background (residual 0, the median
        # too) made every moving pixel untrusted: 0.43 px EPE instead of 0.03 on the
        # synthetic object over a still background.
        limit = max(trust * float(np.median(r)), 2.0)
        mask = (r <= limit).astype(np.uint8)
    # The median visits every distinct gray level of its window at every pixel: a
    # quarter of the levels (σ scaled alike) takes about 35% less time and moved the
    # Middlebury EPE of the accurate preset by < 0.0002 px.
    joint = frame >> 2

    def one(c: int) -> NDArray[np.float32]:
        return cv2.ximgproc.weightedMedianFilter(
            joint, np.ascontiguousarray(flow[..., c]), radius, sigma=sigma / 4, mask=mask
        )

    futures = [
        _pool().submit(call_opencv, "weighted median", functools.partial(one, c)) for c in (0, 1)
    ]
    out = np.dstack([f.result() for f in futures])
    if threshold is None:
        return out
    moved = np.hypot(out[..., 0] - flow[..., 0], out[..., 1] - flow[..., 1]) > threshold
    return np.where(moved[..., None], out, flow)


def residual(
    frame0: NDArray[np.uint8], frame1: NDArray[np.uint8], flow: Flow, *, sigma: float = 3.0
) -> NDArray[np.float32]:
    """|frame1(x + flow) − frame0(x)| of the frames' high-pass parts (gray levels).

    The high pass (the frame minus its Gaussian blur of ``sigma`` px) removes the
    smooth part of a lighting change, which would otherwise count as mismatch
    everywhere: with plain intensities and a ramp of ×0.85…×1.2 across frame1, a
    residual-masked median raised the accurate preset's Middlebury EPE from 0.27 to
    0.73 px.
    """

    def high_pass(img: NDArray) -> NDArray[np.float32]:
        f = np.asarray(img, np.float32)
        return f - cv2.GaussianBlur(f, (0, 0), sigma)

    h, w = frame0.shape[:2]
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    warped = cv2.remap(
        high_pass(frame1),
        gx + flow[..., 0],
        gy + flow[..., 1],
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return np.abs(warped - high_pass(frame0))


def variational_refinement(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    flow: Flow,
    *,
    iterations: int = 5,
    sor_iterations: int = 5,
    alpha: float = 20.0,
    gamma: float = 10.0,
    delta: float = 5.0,
) -> Flow:
    """OpenCV's variational refinement (the energy DIS and DeepFlow use) started from ``flow``.

    ``alpha`` weighs smoothness, ``gamma`` gradient constancy, ``delta`` colour
    constancy; ``iterations`` fixed-point (re-linearisation) steps of
    ``sor_iterations`` SOR sweeps each.
    """
    key = ("vr", iterations, sor_iterations, alpha, gamma, delta)

    def make() -> cv2.VariationalRefinement:
        vr = cv2.VariationalRefinement_create()
        vr.setFixedPointIterations(iterations)
        vr.setSorIterations(sor_iterations)
        vr.setAlpha(alpha)
        vr.setGamma(gamma)
        vr.setDelta(delta)
        return vr

    vr = cached(key, make)
    return np.asarray(
        call_opencv("refinement", lambda: vr.calc(frame0, frame1, np.ascontiguousarray(flow))),
        np.float32,
    )
