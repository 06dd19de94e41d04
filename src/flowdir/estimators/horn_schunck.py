"""Horn–Schunck optical flow, coarse to fine with warping (flowdir's own implementation).

No maintained library ships it, so it is written here: a private solver that refines
the flow at one pyramid level, plugged into :func:`flowdir.estimators.pyramid.coarse_to_fine`.
Vectorised with numpy and OpenCV filters.

At each level the second frame is warped towards the first with the current flow
``w0``; the brightness constancy ``I1(x + w) = I0(x)`` is linearised around ``w0`` and
the Horn–Schunck energy

    E(w) = Σ (Ix·(u − u0) + Iy·(v − v0) + It)² + α² (|∇u|² + |∇v|²)

is minimised by Jacobi iterations. A median filter of the flow after every warp
removes outliers (Sun, Roth & Black 2010), which HS otherwise smears around.
"""

from __future__ import annotations

import functools
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..motion import FlowdirError
from .pyramid import coarse_to_fine, warp

__all__ = ["DEFAULTS", "horn_schunck"]

#: Default parameters: the best of a grid on the 8 Middlebury training pairs
#: (``python bench/tune_presets.py search horn-schunck``; mean EPE 0.418 px).
DEFAULTS: dict[str, Any] = dict(
    alpha=0.02,
    iterations=30,
    warps=3,
    downscale=0.7,
    min_size=16,
    median_size=5,
    presmooth=0.5,
    finest_level=0,
)

# Horn & Schunck's neighbour average (weights 1/6 on the sides, 1/12 on the corners).
_AVERAGE = np.array([[1, 2, 1], [2, 0, 2], [1, 2, 1]], np.float32) / 12.0
# Five-point central difference (Sun et al.'s derivative filter).
_DERIV = np.array([[1, -8, 0, 8, -1]], np.float32) / 12.0


def _gradients(img: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    ix = cv2.filter2D(img, -1, _DERIV, borderType=cv2.BORDER_REPLICATE)
    iy = cv2.filter2D(img, -1, _DERIV.T, borderType=cv2.BORDER_REPLICATE)
    return ix, iy


def _hs_solver(
    frame0: NDArray[np.float32],
    frame1: NDArray[np.float32],
    flow: NDArray[np.float32],
    *,
    alpha: float,
    iterations: int,
    warps: int,
    median_size: int,
) -> NDArray[np.float32]:
    """Refine ``flow`` at one level: ``warps`` linearisations × ``iterations`` Jacobi steps."""
    a2 = np.float32(alpha * alpha)
    u = np.ascontiguousarray(flow[..., 0])
    v = np.ascontiguousarray(flow[..., 1])
    ix0, iy0 = _gradients(frame0)
    for _ in range(warps):
        warped, inside = warp(frame1, np.dstack([u, v]))
        ix1, iy1 = _gradients(warped)
        # Averaging both frames' gradients makes the linearisation symmetric.
        ix = 0.5 * (ix0 + ix1)
        iy = 0.5 * (iy0 + iy1)
        it = warped - frame0
        ix[~inside] = 0  # no data where the warp left the frame: smoothness fills in
        iy[~inside] = 0
        it[~inside] = 0
        u0, v0 = u.copy(), v.copy()
        c = it - ix * u0 - iy * v0  # residual at zero flow, so r = c + ix·ū + iy·v̄
        denom = 1.0 / (a2 + ix * ix + iy * iy)
        for _ in range(iterations):
            ub = cv2.filter2D(u, -1, _AVERAGE, borderType=cv2.BORDER_REPLICATE)
            vb = cv2.filter2D(v, -1, _AVERAGE, borderType=cv2.BORDER_REPLICATE)
            r = (c + ix * ub + iy * vb) * denom
            u = ub - ix * r
            v = vb - iy * r
        if median_size > 1:
            u = cv2.medianBlur(u, median_size)
            v = cv2.medianBlur(v, median_size)
    return np.dstack([u, v]).astype(np.float32, copy=False)


def horn_schunck(
    frame0: NDArray,
    frame1: NDArray,
    *,
    alpha: float = DEFAULTS["alpha"],
    iterations: int = DEFAULTS["iterations"],
    warps: int = DEFAULTS["warps"],
    downscale: float = DEFAULTS["downscale"],
    min_size: int = DEFAULTS["min_size"],
    median_size: int = DEFAULTS["median_size"],
    presmooth: float = DEFAULTS["presmooth"],
    finest_level: int = DEFAULTS["finest_level"],
    flow: NDArray | None = None,
) -> NDArray[np.float32]:
    """Horn–Schunck flow from ``frame0`` to ``frame1``, coarse to fine with warping.

    Parameters
    ----------
    frame0, frame1 : ndarray, shape (H, W)
        Gray frames of one size; uint8 frames are read as 0..255 and scaled to 0..1.
    alpha : float
        Smoothness weight, in intensity units of the 0..1 scale: larger is smoother.
    iterations : int
        Jacobi iterations per warp.
    warps : int
        Re-linearisations (warps of frame1) per pyramid level.
    downscale : float
        Size ratio between pyramid levels, in (0, 1).
    min_size : int
        Smallest side (px) of the coarsest level.
    median_size : int
        Median filter applied to the flow after each warp: 1 (off), 3 or 5 px.
    presmooth : float
        σ (px) of a Gaussian applied to both frames first; 0 disables it.
    finest_level : int
        Finest pyramid level solved (0: full resolution); the flow is upsampled from it.
    flow : ndarray, shape (H, W, 2), optional
        Initial flow, e.g. from a faster method.

    Returns
    -------
    ndarray of float32, shape (H, W, 2)
        (dx, dy) in px; dx right, dy down; ``frame0(x) ≈ frame1(x + flow(x))``.

    References
    ----------
    B. K. P. Horn, B. G. Schunck, "Determining optical flow", Artificial Intelligence
    17, 1981. D. Sun, S. Roth, M. J. Black, "Secrets of optical flow estimation and
    their principles", CVPR 2010.

    Examples
    --------
    >>> import numpy as np
    >>> from flowdir import evaluate
    >>> a = evaluate.texture((64, 64), seed=4)
    >>> b = evaluate.fourier_shift(a, 1.3, -0.5)
    >>> f = horn_schunck(a, b)
    >>> [round(float(v), 1) for v in np.median(f[16:-16, 16:-16], axis=(0, 1))]
    [1.3, -0.5]
    """
    if alpha <= 0:
        raise FlowdirError(f"horn-schunck: alpha must be > 0; got {alpha}")
    if iterations < 1 or warps < 1:
        raise FlowdirError(
            f"horn-schunck: iterations and warps must be ≥ 1; got {iterations}, {warps}"
        )
    if median_size not in (1, 3, 5):
        raise FlowdirError(f"horn-schunck: median_size must be 1, 3 or 5; got {median_size}")
    if presmooth < 0:
        raise FlowdirError(f"horn-schunck: presmooth must be ≥ 0 px; got {presmooth}")
    scale = np.float32(1 / 255.0) if frame0.dtype == np.uint8 else np.float32(1.0)
    a = np.asarray(frame0, np.float32) * scale
    b = np.asarray(frame1, np.float32) * scale
    if presmooth > 0:
        a = cv2.GaussianBlur(a, (0, 0), presmooth)
        b = cv2.GaussianBlur(b, (0, 0), presmooth)
    solver = functools.partial(
        _hs_solver, alpha=alpha, iterations=iterations, warps=warps, median_size=median_size
    )
    return coarse_to_fine(
        a, b, solver, downscale=downscale, min_size=min_size, finest_level=finest_level, flow=flow
    )
