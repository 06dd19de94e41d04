"""Large displacements: a reach that does not end where DIS's pyramid does.

DIS and DeepFlow find motion coarse to fine, and a shift that the pyramid's coarsest
level cannot see (or that a short gradient descent does not reach there) is lost:
the presets failed at whole-frame shifts of 32 px (fast, balanced) and 48 px
(accurate), and on MPI-Sintel pairs with 100+ px motion they lost to raw OpenCV.

:func:`large_displacement` builds an initial flow from pieces that do not depend on a
fine pyramid: the frames' dominant shift on reduced copies (phase-correlation peaks
and template matches, each checked: :func:`~flowdir.estimators._shift.dominant_shift`;
a camera pan's reach ends only where the frames stop overlapping), DIS seeded with it on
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
from ._shift import dominant_shift
from .opencv import Flow, cached, call_opencv

__all__ = [
    "despeckle",
    "fuse",
    "large_displacement",
    "unresolved_cells",
    "unresolved_fraction",
    "unresolved_shares",
]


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
        Copies reduced ``2**global_levels`` times give the frames' dominant shift
        (:func:`~flowdir.estimators._shift.dominant_shift`); DIS starts from it (its
        patches keep it only where it matches).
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
        dx, dy, _ = dominant_shift(ga, gb)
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


def _high_pass(img: NDArray, sigma: float = 3.0) -> NDArray[np.float32]:
    f = np.asarray(img, np.float32)
    return f - cv2.GaussianBlur(f, (0, 0), sigma)


def _warp_costs(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    flows: Sequence[Flow],
    size: int,
    *,
    slack: float = 0.0,
) -> NDArray[np.float32]:
    # The residual of :func:`flowdir.estimators.refine.residual`, with the frames'
    # high-pass parts and the pixel grid made once for all candidates.
    h, w = frame0.shape[:2]
    hp0, hp1 = _high_pass(frame0), _high_pass(frame1)
    xs = np.arange(w, dtype=np.float32)[None, :]
    ys = np.arange(h, dtype=np.float32)[:, None]
    costs = np.empty((len(flows), h, w), np.float32)
    for i, flow in enumerate(flows):
        fx, fy = cv2.split(flow)
        gx, gy = fx + xs, fy + ys
        warped = cv2.remap(hp1, gx, gy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        # A vector that leaves the frame matches the replicated border, not the scene:
        # its residual is undefined. The window's mean counts only vectors that stay in
        # the frame (so a right vector near the edge is not charged for its neighbours
        # that leave), and a vector that leaves costs the most (255), so that a
        # candidate which stays in the frame wins there. Charging 255 inside the
        # window's mean too lost a 48 px pan's vectors within 15 px of the exit (fast's
        # fused EPE 3.4 px); charging a typical residual of the candidate (3× its
        # median) instead did worse on the MPI-Sintel large-motion pairs.
        inside = (gx >= -slack) & (gx <= w - 1 + slack) & (gy >= -slack) & (gy <= h - 1 + slack)
        inside = inside.astype(np.float32)
        r = np.abs(warped - hp0) * inside
        cost = cv2.blur(r, (size, size)) / np.maximum(cv2.blur(inside, (size, size)), 1e-3)
        cost[inside == 0] = 255.0
        costs[i] = cost
    return costs


def fuse(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    flows: Sequence[Flow],
    *,
    size: int = 31,
    levels: int = 0,
) -> Flow:
    """Per pixel, the candidate flow with the smallest local warping residual.

    The residual (high-pass, as :func:`flowdir.estimators.refine.residual`, so that a
    lighting change does not count) is averaged over ``size`` × ``size`` px; a vector
    that leaves the frame costs the most. Ties go to the first candidate.

    With ``levels`` > 0 the choice is made on copies of the frames (and candidates)
    reduced ``2**levels`` times (:func:`cv2.pyrDown`), the window ``size`` px of
    those, and the chosen candidate's full-resolution vectors are kept: on 1024×436
    frames with 3 candidates about 40 ms instead of 300 ms at ``levels=1``, and on the
    7 MPI-Sintel large-motion pairs, with fast's candidates, a lower mean EPE (21.95
    vs 22.57 px: the 62 px window of the frames is the steadier vote).

    Parameters
    ----------
    frame0, frame1 : ndarray of uint8, shape (H, W)
    flows : sequence of ndarray of float32, shape (H, W, 2)
        Candidates, the preferred one first.
    size : int
        Side of the averaging window, px of the (reduced) frames (odd).
    levels : int
        Choose on copies reduced ``2**levels`` times (≥ 0).

    Returns
    -------
    ndarray of float32, shape (H, W, 2)
    """
    if not flows:
        raise FlowdirError("fuse: no candidate flow")
    if levels < 0:
        raise FlowdirError(f"fuse: levels must be ≥ 0; got {levels}")
    h, w = frame0.shape[:2]
    a, b, small = frame0, frame1, list(flows)
    for _ in range(levels):
        a, b = cv2.pyrDown(a), cv2.pyrDown(b)
    if levels:
        sh, sw = a.shape[:2]
        small = [cv2.resize(f, (sw, sh), interpolation=cv2.INTER_AREA) for f in flows]
        for f in small:
            f[..., 0] *= sw / w
            f[..., 1] *= sh / h
    # On reduced copies a vector counts as in the frame up to 1 px (of the copies)
    # beyond its border: else a reduced pixel straddling a pan's exit hands a column of
    # in-frame vectors to a wrong candidate (0.53 px mean EPE on a 128 px pan, not 0.02).
    costs = _warp_costs(a, b, small, size, slack=1.0 if levels else 0.0)
    # A running minimum (strictly lower wins: ties go to the earlier candidate), labels
    # as uint8, np.copyto: an argmin over the stack and boolean indexing took 4× as long.
    best, label = costs[0], np.zeros(costs.shape[1:], np.uint8)
    for i in range(1, len(flows)):
        label[costs[i] < best] = i
        np.minimum(best, costs[i], out=best)
    if levels:
        label = cv2.resize(label, (w, h), interpolation=cv2.INTER_NEAREST)
    out = np.array(flows[0], np.float32, copy=True)
    for i in range(1, len(flows)):
        np.copyto(out, flows[i], where=(label == i)[..., None])
    return out


def despeckle(flow: Flow, *, ksize: int = 5, threshold: float = 0.5) -> Flow:
    """A cheap outlier filter: each component's ``ksize`` × ``ksize`` median
    (:func:`cv2.medianBlur`), kept only where it moves the vector by more than
    ``threshold`` px.

    After :func:`fuse` it removes isolated wrong picks at the seams between candidates
    for about 10 ms on 1024×436 (the image-guided weighted median it replaces took
    ≈3 s there, 30× raw DIS fast).

    Parameters
    ----------
    flow : ndarray of float32, shape (H, W, 2)
    ksize : {3, 5}
        Window side, px (OpenCV's float median takes 3 or 5).
    threshold : float
        px.
    """
    if ksize not in (3, 5):
        raise FlowdirError(f"despeckle: ksize must be 3 or 5; got {ksize}")
    planes = cv2.split(np.asarray(flow, np.float32))
    med = [cv2.medianBlur(p, ksize) for p in planes]
    dx, dy = med[0] - planes[0], med[1] - planes[1]
    moved = dx * dx + dy * dy > threshold * threshold
    out = np.array(flow, np.float32, copy=True)
    np.copyto(out, cv2.merge(med), where=moved[..., None])
    return out


def _unexplained(
    frame0: NDArray[np.uint8], frame1: NDArray[np.uint8], flow: Flow, step: int, level: float
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """On every ``step``-th pixel of each ``step``-th row: which are textured (a 3 px
    diagonal neighbour differs by more than ``level``) and which of those ``flow``
    leaves unexplained (|frame1(x + flow) − frame0(x)| > ``level``, nearest pixel, the
    frame's border beyond it). The check runs on every pair of a video: strided views,
    and one nearest-pixel :func:`cv2.remap` for the gather (with the per-cell sums,
    0.54 vs 0.71 ms per Middlebury or MPI-Sintel pair on one core for numpy's round,
    clip and take; the same shares on those 15 pairs with fast's and balanced's flows;
    x + dx summed in float32, so one sample in ~13 000 of a whole-frame 96 px shift
    rounds the other way). ``flow`` may be any (H, W, 2) view (the presets' is planar)."""
    h, w = frame0.shape[:2]
    o = step // 2
    a = np.ascontiguousarray(frame0[o : h - 3 : step, o : w - 3 : step])
    ny, nx = a.shape
    textured = (
        cv2.absdiff(a, np.ascontiguousarray(frame0[o + 3 : h : step, o + 3 : w : step][:ny, :nx]))
        > level
    )
    f = flow[o : h - 3 : step, o : w - 3 : step]
    mx = np.add(f[..., 0], np.arange(o, w - 3, step, dtype=np.float32), dtype=np.float32)
    my = np.add(f[..., 1], np.arange(o, h - 3, step, dtype=np.float32)[:, None], dtype=np.float32)
    seen = cv2.remap(frame1, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    bad = cv2.absdiff(seen, a) > level
    bad &= textured
    return textured, bad


def _per_cell(mask: NDArray[np.bool_], rows: int, cols: int, k: int) -> NDArray[np.int32]:
    """Count of True in each ``k`` × ``k`` block (rows of blocks first: 2.5× numpy's
    4-D sum over bools)."""
    m = mask[: rows * k, : cols * k].view(np.uint8).reshape(rows, k, cols * k)
    return m.sum(axis=1, dtype=np.int32).reshape(rows, cols, k).sum(axis=2)


def unresolved_shares(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    flow: Flow,
    *,
    step: int = 4,
    level: float = 12.0,
    cell: int = 64,
    share: float = 0.5,
    min_textured: int = 20,
) -> tuple[float, float]:
    """:func:`unresolved_fraction` and :func:`unresolved_cells` from one sampling.

    The presets' large-motion check needs both on every pair (of a video too): one
    pass over the samples costs half of the two calls.

    Parameters
    ----------
    frame0, frame1 : ndarray of uint8, shape (H, W)
    flow : ndarray of float32, shape (H, W, 2)
        (dx, dy) in px; dy down.
    step, level, cell, share, min_textured
        As in :func:`unresolved_fraction` (px, gray levels) and
        :func:`unresolved_cells` (px, fraction, samples).

    Returns
    -------
    (float, float)
        The fraction of textured samples left unexplained, and the fraction of cells
        that fail; each in [0, 1].
    """
    textured, bad = _unexplained(frame0, frame1, flow, step, level)
    n = int(np.count_nonzero(textured))
    fraction = float(np.count_nonzero(bad)) / n if n else 0.0
    k = max(1, cell // step)
    rows, cols = bad.shape[0] // k, bad.shape[1] // k
    if rows == 0 or cols == 0:
        return fraction, 0.0
    n_bad, n_tex = _per_cell(bad, rows, cols, k), _per_cell(textured, rows, cols, k)
    failed = (n_tex >= min_textured) & (n_bad > share * np.maximum(n_tex, 1))
    return fraction, float(failed.mean())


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
    within ``level`` of the pixel) do not count.

    Returns
    -------
    float
        In [0, 1]; 0 when no sampled pixel is textured.
    """
    textured, bad = _unexplained(frame0, frame1, flow, step, level)
    n = int(np.count_nonzero(textured))
    return float(np.count_nonzero(bad)) / n if n else 0.0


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
    return unresolved_shares(
        frame0, frame1, flow, step=step, level=level, cell=cell, share=share,
        min_textured=min_textured,
    )[1]  # fmt: skip
