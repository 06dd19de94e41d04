"""The coarse-to-fine mechanism that flowdir's own solvers plug into.

A solver refines a flow at one pyramid level: ``solver(frame0, frame1, flow) -> flow``
with float32 frames of one level and the (H, W, 2) flow upsampled from the level
above (zeros at the coarsest). :func:`coarse_to_fine` builds the pyramids, runs the
solver from the coarsest level to the finest and rescales the flow between levels.

Flows are (dx, dy) in pixels of their level, dx right and dy **down**.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np
from numpy.typing import NDArray

from ..motion import FlowdirError

__all__ = ["coarse_to_fine", "gaussian_pyramid", "resize_flow", "warp"]

Image = NDArray[np.float32]
Flow = NDArray[np.float32]
Solver = Callable[[Image, Image, Flow], Flow]


def gaussian_pyramid(
    image: NDArray, *, downscale: float = 0.5, min_size: int = 16, max_levels: int | None = None
) -> list[Image]:
    """Levels from the full image (first) down while both sides stay ≥ ``min_size`` px.

    Each level is the previous one blurred with σ = √(1/downscale² − 1)/2 px (0.87 px
    for halving: enough to keep aliasing out of the coarser grid) and resized.
    """
    if not 0 < downscale < 1:
        raise FlowdirError(f"downscale must be in (0, 1); got {downscale}")
    level = np.asarray(image, np.float32)
    levels = [level]
    sigma = math.sqrt(1.0 / downscale**2 - 1.0) / 2.0
    while max_levels is None or len(levels) < max_levels:
        h, w = level.shape[:2]
        nh, nw = round(h * downscale), round(w * downscale)
        if min(nh, nw) < min_size:
            break
        blurred = cv2.GaussianBlur(level, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
        level = cv2.resize(blurred, (nw, nh), interpolation=cv2.INTER_LINEAR)
        levels.append(level)
    return levels


def resize_flow(flow: Flow, shape: tuple[int, int]) -> Flow:
    """``flow`` resampled to ``shape`` (H, W), its vectors scaled with the image."""
    h, w = shape
    fh, fw = flow.shape[:2]
    if (fh, fw) == (h, w):
        return flow
    out = cv2.resize(flow, (w, h), interpolation=cv2.INTER_LINEAR)
    out[..., 0] *= w / fw
    out[..., 1] *= h / fh
    return out


def _grid(shape: tuple[int, int]) -> tuple[Image, Image]:
    h, w = shape
    return np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))


def warp(
    image: NDArray, flow: Flow, *, interpolation: int = cv2.INTER_LINEAR
) -> tuple[Image, NDArray[np.bool_]]:
    """``image`` sampled at ``x + flow(x)``, and where that stayed inside the frame.

    With ``image`` the second frame and ``flow`` from the first to it, the result
    lines up with the first frame. Outside samples replicate the border.
    """
    h, w = flow.shape[:2]
    gx, gy = _grid((h, w))
    mx = gx + flow[..., 0]
    my = gy + flow[..., 1]
    out = cv2.remap(
        np.asarray(image, np.float32), mx, my, interpolation, borderMode=cv2.BORDER_REPLICATE
    )
    inside = (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)
    return out, inside


def coarse_to_fine(
    frame0: NDArray,
    frame1: NDArray,
    solver: Solver,
    *,
    downscale: float = 0.5,
    min_size: int = 16,
    max_levels: int | None = None,
    finest_level: int = 0,
    flow: Flow | None = None,
) -> Flow:
    """Run ``solver`` over Gaussian pyramids of the frames, coarsest level first.

    Parameters
    ----------
    frame0, frame1 : ndarray, shape (H, W)
        Gray frames of one size (any real dtype; used as float32).
    solver : callable
        ``solver(level0, level1, flow) -> flow`` refines an (h, w, 2) flow at one level.
    downscale : float
        Size ratio between consecutive levels, in (0, 1).
    min_size : int
        Smallest side (px) of the coarsest level.
    max_levels : int, optional
        At most this many levels (1: the full image only).
    finest_level : int
        Stop after this level (0: full resolution; 1: one level coarser, ...) and
        upsample the flow from there: a large saving for a small loss of detail.
    flow : ndarray, shape (H, W, 2), optional
        Initial flow at full resolution (e.g. from a faster method); it starts the
        coarsest level, scaled down.

    Returns
    -------
    ndarray of float32, shape (H, W, 2)
        (dx, dy) in px at full resolution.
    """
    p0 = gaussian_pyramid(frame0, downscale=downscale, min_size=min_size, max_levels=max_levels)
    p1 = gaussian_pyramid(frame1, downscale=downscale, min_size=min_size, max_levels=max_levels)
    coarse = p0[-1].shape[:2]
    current = (
        np.zeros((*coarse, 2), np.float32)
        if flow is None
        else resize_flow(np.asarray(flow, np.float32), coarse)
    )
    last = min(max(finest_level, 0), len(p0) - 1)
    for a, b in zip(reversed(p0[last:]), reversed(p1[last:]), strict=True):
        current = solver(a, b, resize_flow(current, a.shape[:2]))
    return resize_flow(current, p0[0].shape[:2])
