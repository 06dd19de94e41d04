"""Large displacements: a reach that does not end where DIS's pyramid does.

DIS and DeepFlow find motion coarse to fine, and a shift that the pyramid's coarsest
level cannot see (or that a short gradient descent does not reach there) is lost:
the presets failed at whole-frame shifts of 32 px (fast, balanced) and 48 px
(accurate), and on MPI-Sintel pairs with 100+ px motion they lost to raw OpenCV.

:func:`large_displacement` builds an initial flow from pieces that do not depend on a
fine pyramid: the frames' dominant shift by phase correlation on reduced copies
(:func:`cv2.phaseCorrelate`, unlimited reach for a camera pan), DIS seeded with it on
copies reduced 2**levels times (where a 100 px motion is a few px), and optionally
sparse SIFT matches and the forward–backward-consistent coarse vectors turned into a
dense field by edge-aware interpolation (OpenCV ximgproc's EdgeAwareInterpolator, the
EpicFlow scheme of Revaud et al. 2015). The presets refine it (DIS started from it)
and keep, pixel by pixel, whichever of that and their plain flow the frames agree
with better (:func:`fuse`): a guard against the initial flow being wrong.

Flows are (H, W, 2) float32 (dx, dy) in px, dy down; frames 8-bit gray.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from ..motion import FlowdirError
from . import opencv
from .opencv import Flow, cached, call_opencv
from .refine import residual

__all__ = ["fuse", "large_displacement", "unresolved_cells", "unresolved_fraction"]


def _reduce(img: NDArray[np.uint8], levels: int) -> NDArray[np.uint8]:
    for _ in range(levels):
        img = cv2.pyrDown(img)
    return img


def _resize_flow(flow: Flow, shape: tuple[int, int]) -> Flow:
    h, w = shape
    out = cv2.resize(flow, (w, h), interpolation=cv2.INTER_LINEAR)
    out[..., 0] *= w / flow.shape[1]
    out[..., 1] *= h / flow.shape[0]
    return out


def _global_shift(a: NDArray[np.uint8], b: NDArray[np.uint8]) -> tuple[float, float, float]:
    """Dominant translation a → b by phase correlation (px of a), and its peak response."""
    fa, fb = np.float32(a), np.float32(b)
    win = cached(("hann", a.shape), lambda: cv2.createHanningWindow(a.shape[::-1], cv2.CV_32F))
    (dx, dy), response = call_opencv("phase correlation", lambda: cv2.phaseCorrelate(fa, fb, win))
    return float(dx), float(dy), float(response)


def _sift_matches(
    a: NDArray[np.uint8], b: NDArray[np.uint8], ratio: float
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    sift = cached(("sift",), lambda: cv2.SIFT_create(contrastThreshold=0.02))
    ka, da = sift.detectAndCompute(a, None)
    kb, db = sift.detectAndCompute(b, None)
    if da is None or db is None or len(ka) < 2 or len(kb) < 2:
        return np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32)
    matcher = cached(("bf-l2",), lambda: cv2.BFMatcher(cv2.NORM_L2))
    pairs = matcher.knnMatch(da, db, k=2)
    good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    p0 = np.float32([ka[m.queryIdx].pt for m in good]).reshape(-1, 2)
    p1 = np.float32([kb[m.trainIdx].pt for m in good]).reshape(-1, 2)
    return p0, p1


def _grid_matches(
    forward: Flow, backward: Flow, step: int, tolerance: float
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Grid points of ``forward`` whose vector ``backward`` undoes (within ``tolerance`` px)."""
    h, w = forward.shape[:2]
    ys, xs = np.mgrid[step // 2 : h : step, step // 2 : w : step]
    p0 = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)
    v = forward[ys.ravel(), xs.ravel()]
    p1 = p0 + v
    inside = (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)
    q = np.clip(np.rint(p1), 0, [w - 1, h - 1]).astype(int)
    back = backward[q[:, 1], q[:, 0]]
    ok = inside & (np.hypot(*(v + back).T) <= tolerance)
    return p0[ok], p1[ok]


def _interpolate(
    a: NDArray[np.uint8], b: NDArray[np.uint8], p0: NDArray[np.float32], p1: NDArray[np.float32]
) -> Flow:
    epic = cached(("epic-large",), cv2.ximgproc.createEdgeAwareInterpolator)
    return np.asarray(
        call_opencv(
            "edge-aware interpolation",
            lambda: epic.interpolate(a, p0.reshape(-1, 1, 2), b, p1.reshape(-1, 1, 2)),
        ),
        np.float32,
    )


def large_displacement(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    *,
    levels: int = 2,
    preset: str = "medium",
    global_levels: int = 3,
    interpolate: bool = False,
    sift: bool = True,
    ratio: float = 0.8,
) -> Flow:
    """A dense initial flow for motions beyond a coarse-to-fine pyramid's reach.

    Parameters
    ----------
    frame0, frame1 : ndarray of uint8, shape (H, W)
        Gray frames of one size.
    levels : int
        DIS runs on copies reduced ``2**levels`` times (:func:`cv2.pyrDown`), where a
        motion is ``2**levels`` times shorter, with all its pyramid levels and
        gradient-descent iterations (cheap there).
    preset : {"ultrafast", "fast", "medium"}
        The DIS preset on the reduced copies.
    global_levels : int
        Phase correlation of copies reduced ``2**global_levels`` times gives the frames'
        dominant shift; DIS starts from it (its patches keep it only where it matches).
        Negative: no global shift.
    interpolate : bool
        Densify sparse matches by edge-aware interpolation (EpicFlow's scheme) instead
        of upsampling the reduced DIS flow: the DIS vectors on a grid that a backward
        DIS run undoes, plus SIFT matches (``sift``) passing Lowe's ``ratio`` test.
        About 0.3 s more on 1024×436 frames; on the MPI-Sintel large-motion pairs it did
        not pay (a few wrong SIFT matches on blurred, occluded frames spread wide).
    sift, ratio : bool, float
        See ``interpolate``.

    Returns
    -------
    ndarray of float32, shape (H, W, 2)
        (dx, dy) in px of the full frames; dy down.

    References
    ----------
    J. Revaud, P. Weinzaepfel, Z. Harchaoui, C. Schmid, "EpicFlow: Edge-Preserving
    Interpolation of Correspondences for Optical Flow", CVPR 2015.

    Examples
    --------
    >>> import numpy as np
    >>> from flowdir import evaluate
    >>> a = evaluate.texture((240, 320), seed=5).astype(np.uint8)
    >>> b = np.roll(a, (-25, 70), axis=(0, 1))  # content moves 70 px right, 25 up
    >>> f = large_displacement(a, b)
    >>> [round(float(np.median(f[..., c]))) for c in (0, 1)]
    [70, -25]
    """
    if frame0.dtype != np.uint8 or frame0.ndim != 2 or frame0.shape != frame1.shape:
        raise FlowdirError("large_displacement: frames must be 8-bit gray of one size")
    if levels < 0:
        raise FlowdirError(f"large_displacement: levels must be ≥ 0; got {levels}")
    shape = frame0.shape[:2]
    a, b = _reduce(frame0, levels), _reduce(frame1, levels)
    seed = None
    if global_levels >= 0:
        ga, gb = _reduce(frame0, global_levels), _reduce(frame1, global_levels)
        dx, dy, _ = _global_shift(ga, gb)
        s = 2.0 ** (global_levels - levels)
        seed = np.empty((*a.shape, 2), np.float32)
        seed[..., 0], seed[..., 1] = dx * s, dy * s
    coarse = opencv.dis(a, b, preset=preset, initial=seed)
    if not interpolate:
        return _resize_flow(coarse, shape)
    back_seed = None if seed is None else -seed
    backward = opencv.dis(b, a, preset=preset, initial=back_seed)
    scale = 2.0**levels
    p0, p1 = _grid_matches(coarse, backward, step=4, tolerance=1.0)
    p0, p1 = p0 * scale, p1 * scale
    if sift:
        s0, s1 = _sift_matches(cv2.pyrDown(frame0), cv2.pyrDown(frame1), ratio)
        p0, p1 = np.concatenate([p0, s0 * 2]), np.concatenate([p1, s1 * 2])
    if len(p0) < 8:
        return _resize_flow(coarse, shape)
    return _interpolate(frame0, frame1, p0, p1)


def _warp_cost(
    frame0: NDArray[np.uint8], frame1: NDArray[np.uint8], flow: Flow, size: int
) -> NDArray[np.float32]:
    r = residual(frame0, frame1, flow)
    h, w = frame0.shape[:2]
    gx = np.arange(w, dtype=np.float32)[None, :] + flow[..., 0]
    gy = np.arange(h, dtype=np.float32)[:, None] + flow[..., 1]
    # A vector that leaves the frame matches the replicated border, not the scene: its
    # residual is undefined. The window's mean counts only vectors that stay in the
    # frame (so a right vector near the edge is not charged for its neighbours that
    # leave), and a vector that leaves costs the most (255), so that a candidate
    # which stays in the frame (the raw flow, when it is one) wins there. Charging
    # 255 inside the window's mean too lost a 48 px pan's vectors within 15 px of the
    # exit (fast's fused EPE 3.4 px); charging a typical residual of the candidate (3×
    # its median) instead did worse on the MPI-Sintel large-motion pairs.
    inside = ((gx >= 0) & (gx <= w - 1) & (gy >= 0) & (gy <= h - 1)).astype(np.float32)
    cost = cv2.blur(r * inside, (size, size)) / np.maximum(cv2.blur(inside, (size, size)), 1e-3)
    cost[inside == 0] = 255.0
    return cost


def fuse(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    flows: Sequence[Flow],
    *,
    size: int = 31,
) -> Flow:
    """Per pixel, the candidate flow with the smallest local warping residual.

    The residual (:func:`flowdir.estimators.refine.residual`, high-pass so that a
    lighting change does not count) is averaged over ``size`` × ``size`` px; a vector
    that leaves the frame costs the most. Ties go to the first candidate.

    Parameters
    ----------
    frame0, frame1 : ndarray of uint8, shape (H, W)
    flows : sequence of ndarray of float32, shape (H, W, 2)
        Candidates, the preferred one first.
    size : int
        Side of the averaging window, px (odd).

    Returns
    -------
    ndarray of float32, shape (H, W, 2)
    """
    if not flows:
        raise FlowdirError("fuse: no candidate flow")
    costs = np.stack([_warp_cost(frame0, frame1, f, size) for f in flows])
    best = np.argmin(costs, axis=0)
    out = np.array(flows[0], np.float32, copy=True)
    for i in range(1, len(flows)):
        pick = best == i
        out[pick] = flows[i][pick]
    return out


def unresolved_fraction(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    flow: Flow,
    *,
    step: int = 4,
    level: float = 12.0,
) -> float:
    """Fraction of textured pixels that ``flow`` leaves unexplained: a cheap large-motion check.

    On every ``step``-th pixel of each ``step``-th row, the gray-level difference
    |frame1(x + flow) − frame0(x)| (nearest pixel) is compared with ``level``; pixels of
    frame0 flat enough that any vector would explain them (a 3 px neighbourhood
    within ``level`` of the pixel) do not count. About 0.1 ms on 640×480.

    Returns
    -------
    float
        In [0, 1]; 0 when no sampled pixel is textured.
    """
    h, w = frame0.shape[:2]
    ys, xs = np.mgrid[step // 2 : h - 3 : step, step // 2 : w - 3 : step]
    a = frame0[ys, xs].astype(np.int16)
    textured = np.abs(a - frame0[ys + 3, xs + 3]) > level
    if not textured.any():
        return 0.0
    ys, xs, a = ys[textured], xs[textured], a[textured]
    f = flow[ys, xs]
    x1 = np.clip(np.rint(xs + f[:, 0]), 0, w - 1).astype(np.intp)
    y1 = np.clip(np.rint(ys + f[:, 1]), 0, h - 1).astype(np.intp)
    return float(np.mean(np.abs(frame1[y1, x1].astype(np.int16) - a) > level))


def unresolved_cells(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    flow: Flow,
    *,
    step: int = 4,
    level: float = 12.0,
    cell: int = 64,
    share: float = 0.5,
    min_textured: int = 20,
) -> float:
    """Fraction of ``cell`` × ``cell`` px cells where ``flow`` leaves most texture unexplained.

    The samples of :func:`unresolved_fraction`, counted per cell: a cell with at least
    ``min_textured`` textured samples of which more than ``share`` are unexplained is a
    failure. One fast object fails a few cells wholly while the frame's share stays
    low; diffuse errors (fine texture, occlusion) spread thin over many cells.

    Returns
    -------
    float
        In [0, 1]; 0 when the frame holds no whole cell.
    """
    h, w = frame0.shape[:2]
    ys, xs = np.mgrid[step // 2 : h - 3 : step, step // 2 : w - 3 : step]
    a = frame0[ys, xs].astype(np.int16)
    textured = np.abs(a - frame0[ys + 3, xs + 3]) > level
    f = flow[ys, xs]
    x1 = np.clip(np.rint(xs + f[..., 0]), 0, w - 1).astype(np.intp)
    y1 = np.clip(np.rint(ys + f[..., 1]), 0, h - 1).astype(np.intp)
    bad = textured & (np.abs(frame1[y1, x1].astype(np.int16) - a) > level)
    k = max(1, cell // step)
    rows, cols = bad.shape[0] // k, bad.shape[1] // k
    if rows == 0 or cols == 0:
        return 0.0
    n_bad = bad[: rows * k, : cols * k].reshape(rows, k, cols, k).sum(axis=(1, 3))
    n_tex = textured[: rows * k, : cols * k].reshape(rows, k, cols, k).sum(axis=(1, 3))
    failed = (n_tex >= min_textured) & (n_bad > share * np.maximum(n_tex, 1))
    return float(failed.mean())
