"""Moving pixels grouped into objects that each move one way.

The flow is block-averaged to a coarse grid (``step`` × ``step`` source pixels a
cell, 4 by default: 1/16 of the pixels, so segmenting costs well under a
millisecond at 640×480). Moving cells are grouped into 8-connected regions; a
region whose cells do not agree on one direction (two cars side by side going
opposite ways) is split by 2-means on its velocity vectors, recursively, as long
as the two halves differ in direction by more than ``split_angle``. Something that
moves *with* an object (its shadow) has its velocity and stays part of it.

Coordinates are source pixels, image axes: x to the right, y **down**. Velocities
are px/s (px per pair when the flow has no ``dt``). Directions follow
``reference`` (see :mod:`flowdir.motion`); they are never computed here but by
:func:`flowdir.motion.direction` / :func:`flowdir.circular.from_sums`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .. import circular, motion
from ..field import CameraMotion, FlowField, estimate_noise_floor
from ..motion import FlowdirError

__all__ = [
    "MovingObject",
    "agree",
    "coarse_flow",
    "merge",
    "merge_close",
    "moving_cells",
    "segment",
]


@dataclass(frozen=True)
class MovingObject:
    """One region that moves as one.

    Attributes
    ----------
    box : (x, y, w, h)
        Bounding box, top-left corner and size, source pixels (y down).
    area : float
        Moving area, px² of the source image (cells × step²).
    centroid : (x, y)
        Centre of the moving area, source pixels (y down).
    vx, vy : float
        Mean velocity, px/s (px/pair without ``dt``), image axes (vy > 0 = down).
    speed : float
        Length of the mean velocity, px/s.
    direction : float
        Direction of the mean velocity in degrees under ``reference``.
    speed_std, direction_std : float
        Spread over the object's cells: standard deviation of the cells' speeds
        (px/s) and the circular standard deviation of their directions (deg).
    speed_se, direction_se : float
        Standard errors: the spreads over √cells (cells are not independent — the
        flow is smooth — so read these as lower bounds).
    cells : int
        Number of grid cells (``step`` × ``step`` source pixels each) in the object.
    step : int
        Grid step, source pixels.
    reference : str
        Direction reference.
    """

    box: tuple[int, int, int, int]
    area: float
    centroid: tuple[float, float]
    vx: float
    vy: float
    speed: float
    direction: float
    speed_std: float
    direction_std: float
    speed_se: float
    direction_se: float
    cells: int
    step: int
    reference: str = "right-ccw"

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["box"], d["centroid"] = list(self.box), list(self.centroid)
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()
        }


def coarse_flow(
    flow: FlowField, *, step: int = 4, camera: CameraMotion | None = None
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Block means of the flow over ``step`` × ``step`` source pixels (px per pair).

    Parameters
    ----------
    flow : FlowField
        Dense flow, px per pair, image axes (dy > 0 = down).
    step : int
        Cell size, source pixels. Rows/columns beyond a whole cell are dropped.
    camera : CameraMotion, optional
        Global motion to subtract first (what the camera did), sampled per cell.

    Returns
    -------
    dx, dy : ndarray, float32, shape (H // step, W // step)
        Cell (i, j) covers source pixels x ∈ [step·j, step·(j+1)), y ∈ [step·i, step·(i+1)).

    Examples
    --------
    >>> f = FlowField(np.ones((8, 8)), np.zeros((8, 8)))
    >>> coarse_flow(f, step=4)[0].shape
    (2, 2)
    """
    step = _step(step)
    h, w = flow.shape
    hs, ws = h // step, w // step
    if hs == 0 or ws == 0:
        raise FlowdirError(f"step={step} is larger than the flow ({w}×{h} px)")
    dx, dy = flow.dx[: hs * step, : ws * step], flow.dy[: hs * step, : ws * step]
    if step > 1:
        dx = cv2.resize(dx, (ws, hs), interpolation=cv2.INTER_AREA)
        dy = cv2.resize(dy, (ws, hs), interpolation=cv2.INTER_AREA)
    if camera is not None:
        cx, cy = camera.flow((hs, ws), step)
        # sampled at each cell's top-left pixel: the camera's flow is smooth, the
        # (step − 1)/2 px offset from the cell centre changes it negligibly
        dx, dy = dx - cx[:hs, :ws], dy - cy[:hs, :ws]
    return np.ascontiguousarray(dx, np.float32), np.ascontiguousarray(dy, np.float32)


def moving_cells(
    dx: NDArray[np.float32],
    dy: NDArray[np.float32],
    *,
    mask: NDArray[np.bool_] | None = None,
    step: int = 4,
    floor: float | None = None,
    mask_step: int = 1,
) -> NDArray[np.bool_]:
    """Which cells move, on the coarse grid of :func:`coarse_flow`.

    Parameters
    ----------
    dx, dy : ndarray
        Coarse flow, px per pair.
    mask : ndarray of bool, optional
        Moving pixels from elsewhere (e.g. :func:`flowdir.moving.motion_mask`), at
        the source resolution or already at the coarse one. A cell moves when at
        least half of its pixels do.
    step : int
        Grid step (to bring a source-resolution ``mask`` down).
    mask_step : int
        The grid step of ``mask`` itself (px of the source per mask cell): 1 for a
        full-resolution mask, 2 for :class:`flowdir.moving.MotionEvidence`'s half
        resolution grid. It must divide ``step``.
    floor : float, optional
        Without ``mask``: a cell moves when its displacement exceeds ``floor`` px per
        pair. The default is the stand-in ``max(0.5 px, noise floor)`` with the
        noise floor of :func:`flowdir.field.estimate_noise_floor` on the coarse flow.

    Returns
    -------
    ndarray of bool, the coarse grid's shape.
    """
    if mask is not None:
        return _mask_cells(mask, dx.shape, step, mask_step)
    if floor is None:
        floor = _default_floor(dx, dy)
    return (dx * dx + dy * dy) > float(floor) ** 2


def segment(
    flow: FlowField,
    *,
    mask: NDArray[np.bool_] | None = None,
    mask_step: int = 1,
    step: int = 4,
    floor: float | None = None,
    min_area: float = 150.0,
    min_speed: float = 0.0,
    split_angle: float = 40.0,
    camera: CameraMotion | None = None,
    frames: tuple[Any, Any] | None = None,
    before: tuple[Any, float] | None = None,
    reference: str = "right-ccw",
    max_share: float = 1.0,
    merge_gap: float = 0.3,
) -> list[MovingObject]:
    """Moving objects of one pair: connected moving regions, split where directions disagree.

    Parameters
    ----------
    flow : FlowField
        Dense flow of the pair, px per pair, image axes (y down); ``flow.dt`` (s)
        makes velocities px/s.
    mask : ndarray of bool, optional
        Moving pixels (source or grid resolution); see :func:`moving_cells`.
        Without it, ``|flow| > floor`` stands in.
    mask_step : int
        Source pixels per cell of ``mask`` (1: full resolution; 2 for
        :class:`flowdir.moving.MotionEvidence`); see :func:`moving_cells`.
    step : int
        Grid step in source pixels (4: work at 1/4 resolution).
    floor : float, optional
        Displacement (px per pair) above which a cell moves, when no mask is given.
    min_area : float
        Drop objects smaller than this, px² of the source image.
    min_speed : float
        Drop objects slower than this, px/s (px/pair without ``dt``). An object whose
        own (refined) displacement is not above the moving floor (0.5 px per pair
        with a ``mask``) is dropped too: debris at the edge of what moves.
    split_angle : float
        Split a region in two when 2-means on its velocities gives halves whose
        directions differ by more than this (degrees).
    camera : CameraMotion, optional
        Global motion subtracted before anything else.
    frames : (gray0, gray1), optional
        The pair's two frames (uint8 gray, or BGR). When given, each object's
        velocity is refined by pyramidal Lucas–Kanade on points inside its core
        (its cells less a one-cell rim, where dense flow smears into the
        background), started from the dense flow; the velocity is the median of
        the points' displacements, less the ``camera``'s motion there. A point
        whose window has no texture (a car's flat roof) keeps the dense flow's
        displacement. Dense presets such as ``fast`` smooth the flow of small
        objects (−30 % speed at 320×240); this brings it to ~1 % (CRF 23).
    before : (gray, seconds), optional
        The frame before ``frames[0]`` and the time from it to ``frames[0]`` (s).
        With it the refinement measures each point's displacement over both
        intervals (a centred difference), where the point moved alike over both.
        Strong compression jitters where the decoded frames put an object (the
        encoder's motion vectors lag, the residual catches up): at CRF 35 one pair's
        displacement of a 1.5 px/frame object is 14–24 % short in the median, over
        two pairs 3 %, over twenty 1 %. A moving ``camera`` is taken to have moved
        alike over both intervals.
    reference : str
        Direction reference, e.g. ``"right-ccw"`` (0° right, counter-clockwise on screen).
    max_share : float
        Drop a region covering more than this share of the frame: the scene moving
        as a whole (a camera pan, a shaking camera) is no object. 1: keep all.
    merge_gap : float
        Pieces that move alike (:func:`agree`) and whose boxes are at most this share
        of the larger one's size apart are one object (:func:`merge_close`): a big
        low-texture body (a car's roof, a bus) gives evidence only at its edges and
        windows, in pieces. 0: no merging.

    Returns
    -------
    list of MovingObject, largest first.

    Examples
    --------
    >>> dx = np.zeros((64, 64), np.float32); dy = np.zeros_like(dx)
    >>> dx[8:24, 8:40] = 3.0; dx[32:48, 8:40] = -3.0   # two bands, opposite ways
    >>> objs = segment(FlowField(dx, dy, dt=0.04), floor=1.0, min_area=100)
    >>> sorted(round(o.direction) for o in objs), [round(o.speed) for o in objs]
    ([0, 180], [75, 75])
    """
    step = _step(step)
    dt = flow.dt if flow.dt is not None else 1.0
    if mask is None:
        dx, dy = coarse_flow(flow, step=step, camera=camera)
        if floor is None:
            floor = _default_floor(dx, dy)
        moving = moving_cells(dx, dy, floor=floor)
    else:
        h, w = flow.shape
        hs, ws = h // step, w // step
        if hs == 0 or ws == 0:
            raise FlowdirError(f"step={step} is larger than the flow ({w}×{h} px)")
        moving = _mask_cells(mask, (hs, ws), step, mask_step)
    # An object must itself move: its mean displacement above the floor (0.5 px with a mask).
    least = max(min_speed * dt, floor if mask is None else 0.5)
    # Closing bridges one-cell holes for connectivity only; the statistics use moving cells.
    m8 = cv2.morphologyEx(moving.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m8, connectivity=8)
    min_cells = max(1, int(math.ceil(min_area / (step * step))))
    max_cells = max_share * moving.size
    keep = [k for k in range(1, n) if min_cells <= stats[k, cv2.CC_STAT_AREA] <= max_cells]
    if mask is not None:
        # The flow's block means only where a region may become an object: no pass over
        # the whole full-resolution flow (most of a frame does not move).
        dx, dy = _coarse_in(flow, step, [tuple(int(v) for v in stats[k, :4]) for k in keep], camera)
    grays = None if frames is None else (_gray(frames[0]), _gray(frames[1]))
    out: list[MovingObject] = []
    pieces: list[tuple[NDArray[np.bool_], tuple[int, int]]] = []
    for k in keep:
        x, y, w, h = (int(stats[k, i]) for i in range(4))
        sub = (labels[y : y + h, x : x + w] == k) & moving[y : y + h, x : x + w]
        if sub.sum() < min_cells:
            continue
        for piece, (ox, oy) in _split(
            sub, dx[y : y + h, x : x + w], dy[y : y + h, x : x + w], min_cells, split_angle, depth=3
        ):
            pieces.append((piece, (x + ox, y + oy)))
    refined = None
    if grays is not None and pieces:
        prior = None
        if before is not None:
            ratio = float(before[1]) / dt if flow.dt is not None else 1.0
            prior = (_gray(before[0]), ratio) if ratio > 0 else None
        refined = _refine(pieces, dx, dy, step, grays, prior, camera)
    for i, (piece, (x, y)) in enumerate(pieces):
        obj = _describe(
            piece,
            dx[y:, x:],
            dy[y:, x:],
            (x, y),
            step,
            dt,
            reference,
            None if refined is None else refined[i],
        )
        if obj.speed * dt > least:
            out.append(obj)
    if merge_gap > 0 and len(out) > 1:
        out = merge_close(out, gap=merge_gap, step=step)
    out.sort(key=lambda o: -o.area)
    return out


def agree(a: MovingObject, b: MovingObject, *, angle: float = 30.0, ratio: float = 1.6) -> bool:
    """Whether two detections move alike: directions within ``angle`` degrees and
    speeds within a factor ``ratio`` of each other."""
    return _agree(a, b, None, angle=angle, ratio=ratio)


def _agree(
    a: MovingObject,
    b: MovingObject,
    seen: dict[int, tuple[MovingObject, float]] | None,
    *,
    angle: float = 30.0,
    ratio: float = 1.6,
) -> bool:
    """:func:`agree`, each object's direction kept in ``seen`` (by ``id``, with the
    object, so that the id stays its own) for the next comparison."""
    sa, sb = a.speed, b.speed
    if not (sa > 0 and sb > 0):
        return False
    if max(sa, sb) / min(sa, sb) > ratio:
        return False
    da, db = _direction(a, seen), _direction(b, seen)
    return abs(float(motion.angle_difference(da, db))) <= angle


def _direction(o: MovingObject, seen: dict[int, tuple[MovingObject, float]] | None) -> float:
    """``motion.direction(o.vx, o.vy)`` (right-ccw), once per object in ``seen``."""
    if seen is None:
        return float(motion.direction(o.vx, o.vy))
    hit = seen.get(id(o))
    if hit is None:
        hit = seen[id(o)] = (o, float(motion.direction(o.vx, o.vy)))
    return hit[1]


def _gap(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """Distance between two boxes (0 when they touch or overlap), px."""
    gx = max(a[0] - (b[0] + b[2]), b[0] - (a[0] + a[2]), 0.0)
    gy = max(a[1] - (b[1] + b[3]), b[1] - (a[1] + a[3]), 0.0)
    return math.hypot(gx, gy)


def merge(objs: list[MovingObject]) -> MovingObject:
    """One object of several pieces: the union of their boxes, area-weighted centroid
    and velocity, pooled spreads; the direction from the summed velocity."""
    if len(objs) == 1:
        return objs[0]
    w = np.array([o.area for o in objs], float)
    tot = float(w.sum())
    vx = float(w @ [o.vx for o in objs]) / tot
    vy = float(w @ [o.vy for o in objs]) / tot
    cx = float(w @ [o.centroid[0] for o in objs]) / tot
    cy = float(w @ [o.centroid[1] for o in objs]) / tot
    x0 = min(o.box[0] for o in objs)
    y0 = min(o.box[1] for o in objs)
    x1 = max(o.box[0] + o.box[2] for o in objs)
    y1 = max(o.box[1] + o.box[3] for o in objs)
    ref = objs[0].reference
    speed = math.hypot(vx, vy)
    lengths = float(w @ [o.speed for o in objs])
    cm = circular.from_sums(vx * tot, vy * tot, max(lengths, speed * tot), len(objs), reference=ref)
    sstd = math.sqrt(float(w @ [o.speed_std**2 for o in objs]) / tot)
    dstd = math.sqrt(
        float(w @ [(o.direction_std if math.isfinite(o.direction_std) else 0.0) ** 2 for o in objs])
        / tot
    )
    cells = sum(o.cells for o in objs)
    return MovingObject(
        box=(x0, y0, x1 - x0, y1 - y0),
        area=tot,
        centroid=(cx, cy),
        vx=vx,
        vy=vy,
        speed=speed,
        direction=float(cm.direction),
        speed_std=sstd,
        direction_std=dstd,
        speed_se=sstd / math.sqrt(cells),
        direction_se=dstd / math.sqrt(cells),
        cells=cells,
        step=objs[0].step,
        reference=ref,
    )


def merge_close(
    objs: list[MovingObject], *, gap: float = 0.3, step: int = 4, **agree_kw: Any
) -> list[MovingObject]:
    """Merge detections that move alike (:func:`agree`) and lie within ``gap`` × the
    larger box's longer side (plus one cell) of each other, until none are left;
    largest first, so a big body collects its fragments."""
    items = sorted(objs, key=lambda o: -o.area)
    # Whether two objects merge depends on them alone: each pair is judged once, though
    # the scan starts over after every merge. ``held`` keeps every object of this call
    # alive, so that the ids keying ``seen`` and ``judged`` stay theirs.
    held = list(items)
    seen: dict[int, tuple[MovingObject, float]] = {}
    judged: dict[tuple[int, int], bool] = {}
    changed = True
    while changed and len(items) > 1:
        changed = False
        for i in range(len(items)):
            a = items[i]
            group = [a]
            for j in range(i + 1, len(items)):
                b = items[j]
                key = (id(a), id(b))
                close = judged.get(key)
                if close is None:
                    size = max(a.box[2], a.box[3], b.box[2], b.box[3])
                    close = judged[key] = _gap(a.box, b.box) <= gap * size + step and _agree(
                        a, b, seen, **agree_kw
                    )
                if close:
                    group.append(b)
            if len(group) > 1:
                m = merge(group)
                held.append(m)
                items = [m] + [o for o in items if all(o is not g for g in group)]
                items.sort(key=lambda o: -o.area)
                changed = True
                break
    return items


def _mask_cells(
    mask: NDArray[np.bool_], shape: tuple[int, int], step: int, mask_step: int
) -> NDArray[np.bool_]:
    """A moving mask (source or ``mask_step`` resolution) brought to the cell grid
    ``shape``: a cell moves when at least half of its pixels do."""
    hs, ws = shape
    m = np.asarray(mask, dtype=bool)
    if mask_step != 1 and m.shape != (hs, ws):
        if step % mask_step:
            raise FlowdirError(f"mask_step {mask_step} must divide step {step}")
        step //= mask_step
    if m.shape != (hs, ws):
        if m.shape[0] // step != hs or m.shape[1] // step != ws:
            raise FlowdirError(
                f"mask has shape {m.shape}; need the flow's shape or the grid's {(hs, ws)}"
            )
        m8 = m[: hs * step, : ws * step].astype(np.uint8)
        m = cv2.resize(m8 * np.uint8(255), (ws, hs), interpolation=cv2.INTER_AREA) >= 128
    return m


def _coarse_in(
    flow: FlowField,
    step: int,
    boxes: list[tuple[int, int, int, int]],
    camera: CameraMotion | None,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """:func:`coarse_flow` computed only inside ``boxes`` (x, y, w, h in cells); zero
    elsewhere."""
    h, w = flow.shape
    hs, ws = h // step, w // step
    dx = np.zeros((hs, ws), np.float32)
    dy = np.zeros((hs, ws), np.float32)
    for x, y, bw, bh in boxes:
        for src, dst in ((flow.dx, dx), (flow.dy, dy)):
            crop = src[y * step : (y + bh) * step, x * step : (x + bw) * step]
            dst[y : y + bh, x : x + bw] = (
                cv2.resize(crop, (bw, bh), interpolation=cv2.INTER_AREA) if step > 1 else crop
            )
    if camera is not None and boxes:
        cx, cy = camera.flow((hs, ws), step)
        dx -= cx[:hs, :ws]
        dy -= cy[:hs, :ws]
    return dx, dy


def _default_floor(dx: NDArray[np.float32], dy: NDArray[np.float32]) -> float:
    return max(0.5, estimate_noise_floor(FlowField(dx, dy)))


def _step(step: int) -> int:
    if not isinstance(step, (int, np.integer)) or isinstance(step, bool) or step < 1:
        raise FlowdirError(f"step must be a whole number of pixels ≥ 1; got {step!r}")
    return int(step)


def _split(
    sub: NDArray[np.bool_],
    dx: NDArray[np.float32],
    dy: NDArray[np.float32],
    min_cells: int,
    split_angle: float,
    depth: int,
) -> list[tuple[NDArray[np.bool_], tuple[int, int]]]:
    """Pieces of one region (masks cropped to their box, with their offset in ``sub``)."""
    ys, xs = np.nonzero(sub)
    if depth == 0 or ys.size < 2 * min_cells:
        return [(sub, (0, 0))]
    v = np.empty((ys.size, 2), np.float32)
    v[:, 0], v[:, 1] = dx[ys, xs], dy[ys, xs]
    # Mean resultant length: two equal halves θ apart give cos(θ/2); above that, no split.
    r = float(np.hypot(*v.sum(axis=0))) / max(float(np.hypot(v[:, 0], v[:, 1]).sum()), 1e-12)
    if r > math.cos(math.radians(split_angle) / 2):
        return [(sub, (0, 0))]
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 10, 0.01)
    # Start from the two sides of the velocities' principal axis: deterministic. (k-means++
    # seeds from OpenCV's per-thread RNG, whose state depends on what that pool thread
    # did before: the same pair split differently from run to run.)
    c = v - v.mean(axis=0)
    _, vecs = np.linalg.eigh(c.T @ c)
    init = (c @ vecs[:, -1] > 0).astype(np.int32).reshape(-1, 1)
    if init.min() == init.max():
        return [(sub, (0, 0))]
    _, lab, centres = cv2.kmeans(v, 2, init, crit, 1, cv2.KMEANS_USE_INITIAL_LABELS)
    lab = lab.ravel()
    a = motion.direction(centres[:, 0], centres[:, 1])
    if not np.all(np.isfinite(a)) or abs(float(motion.angle_difference(a[0], a[1]))) <= split_angle:
        return [(sub, (0, 0))]
    pieces: list[tuple[NDArray[np.bool_], tuple[int, int]]] = []
    for c in (0, 1):
        part = np.zeros(sub.shape, np.uint8)
        part[ys[lab == c], xs[lab == c]] = 1
        n, labels, stats, _ = cv2.connectedComponentsWithStats(part, connectivity=8)
        for k in range(1, n):
            if stats[k, cv2.CC_STAT_AREA] < min_cells:
                continue
            x, y, w, h = (int(stats[k, i]) for i in range(4))
            p = labels[y : y + h, x : x + w] == k
            for q, (qx, qy) in _split(
                p,
                dx[y : y + h, x : x + w],
                dy[y : y + h, x : x + w],
                min_cells,
                split_angle,
                depth - 1,
            ):
                pieces.append((q, (x + qx, y + qy)))
    return pieces


_ADD = np.add.reduce


def _median(a: NDArray[np.float64]) -> float:
    """``np.median`` of a 1-D float64 array by one sort, bit for bit: numpy's mean of
    the middle value (``0.0 + mid``: −0.0 becomes 0.0) or of the two middle ones
    (``lo + (0.0 + hi)``, then / 2)."""
    s = np.sort(a).tolist()
    n = len(s)
    if n == 0 or s[-1] != s[-1]:  # empty or NaN (sorted last): numpy's own answer
        return float(np.median(a))
    k = n // 2
    return 0.0 + s[k] if n % 2 else (s[k - 1] + (0.0 + s[k])) / 2


def _std(a: NDArray[np.float64], ddof: int = 0) -> float:
    """``np.std`` of a 1-D float64 array by its own steps, bit for bit: the mean as an
    array, the deviations squared and summed, over ``size − ddof``, the root."""
    n = a.size
    dev = a - _ADD(a, keepdims=True) / n
    return math.sqrt(float(_ADD(np.multiply(dev, dev, out=dev))) / (n - ddof))


def _describe(
    piece: NDArray[np.bool_],
    dx: NDArray[np.float32],
    dy: NDArray[np.float32],
    origin: tuple[int, int],
    step: int,
    dt: float,
    reference: str,
    refined: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
) -> MovingObject:
    ys, xs = np.nonzero(piece)
    n = int(ys.size)
    if refined is None:
        ddx = dx[ys, xs].astype(np.float64)
        ddy = dy[ys, xs].astype(np.float64)
    else:
        ddx, ddy = refined
    m = int(ddx.size)
    lengths = np.hypot(ddx, ddy)
    if refined is not None:  # robust: the points' median displacement
        mx, my = _median(ddx), _median(ddy)
    else:
        mx, my = float(_ADD(ddx)) / m, float(_ADD(ddy)) / m
    total = float(_ADD(lengths))
    cm = circular.from_sums(mx * m, my * m, total, m, reference=reference)
    vx, vy = mx / dt, my / dt
    speed_std = _std(lengths) / dt
    x0, y0 = origin
    x_min, x_max, y_min, y_max = int(xs.min()), int(xs.max()), int(ys.min()), int(ys.max())
    half = (step - 1) / 2.0
    return MovingObject(
        box=(
            (x0 + x_min) * step,
            (y0 + y_min) * step,
            (x_max - x_min + 1) * step,
            (y_max - y_min + 1) * step,
        ),
        area=float(n * step * step),
        # whole-number sums, exact: what ndarray.mean gives
        centroid=((x0 + int(xs.sum()) / n) * step + half, (y0 + int(ys.sum()) / n) * step + half),
        vx=vx,
        vy=vy,
        speed=math.hypot(vx, vy),
        direction=float(cm.direction),
        speed_std=speed_std,
        direction_std=float(cm.spread),
        speed_se=speed_std / math.sqrt(m),
        direction_se=float(cm.spread) / math.sqrt(m),
        cells=n,
        step=step,
        reference=cm.reference,
    )


_LK = dict(
    winSize=(9, 9),
    maxLevel=1,
    criteria=(cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 10, 0.02),
    flags=cv2.OPTFLOW_USE_INITIAL_FLOW | cv2.OPTFLOW_LK_GET_MIN_EIGENVALS,
)
_MAX_POINTS = 24
_ALIGN = 2 ** _LK["maxLevel"]
# the crop's margin around the points, px: the LK window at the pyramid's top level
_MARGIN = (_LK["winSize"][0] // 2 + 2) * _ALIGN
# texture below which a point keeps the flow (OpenCV drops points under 1e-4; 1e-3
# sits between a flat car body, ~1e-5–1e-4, and textured objects at CRF 35, ≥ 1e-2)
_FLAT = 1e-3
# crop margin around an object's points (px): the LK window at the pyramid's top level
_K3 = np.ones((3, 3), np.uint8)


def _gray(img: Any) -> NDArray[np.uint8]:
    a = np.asarray(img)
    if a.ndim == 3:
        a = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY if a.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    if a.dtype != np.uint8:
        a = np.clip(np.round(a), 0, 255).astype(np.uint8)
    return a


def _refine(
    pieces: list[tuple[NDArray[np.bool_], tuple[int, int]]],
    dx: NDArray[np.float32],
    dy: NDArray[np.float32],
    step: int,
    grays: tuple[NDArray[np.uint8], NDArray[np.uint8]],
    before: tuple[NDArray[np.uint8], float] | None = None,
    camera: CameraMotion | None = None,
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]] | None]:
    """Per-point displacements (px per pair) of each piece's core by Lucas–Kanade,
    less what ``camera`` did there (the dense flow ``dx``, ``dy`` has it subtracted).

    With ``before`` (the frame before ``grays[0]`` and the ratio of its interval to
    the pair's), each point is also tracked back into it and its displacement is the
    centred difference over both intervals, where the point moved alike over both.
    A point whose window has no texture keeps the dense flow's displacement.
    """
    p0s, ds, counts = [], [], []
    for piece, (x0, y0) in pieces:
        core = cv2.erode(piece.astype(np.uint8), _K3, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        ys, xs = np.nonzero(core)
        if ys.size < 4:
            ys, xs = np.nonzero(piece)
        if ys.size > _MAX_POINTS:
            keep = _spread(int(ys.size))
            ys, xs = ys[keep], xs[keep]
        gx, gy = x0 + xs, y0 + ys
        p0s.append(np.stack([gx * step + (step - 1) / 2.0, gy * step + (step - 1) / 2.0], 1))
        ds.append(np.stack([dx[gy, gx], dy[gy, gx]], 1))
        counts.append(ys.size)
    p0 = np.concatenate(p0s).astype(np.float32).reshape(-1, 1, 2)
    # LK sees the image's motion: the object's own plus the camera's
    cam = _camera_at(camera, p0.reshape(-1, 2))
    d = (np.concatenate(ds) + cam).astype(np.float32)
    # LK on a crop around the points (their windows and displacements), not the whole
    # frames: its pyramids and gradients cost what the objects' size does. The crop
    # starts on the pyramid's grid, so its levels sample the frame's pixels.
    ratio = 1.0 if before is None else before[1]
    reach = float(np.abs(d).max(initial=0.0)) * max(1.0, ratio) + _MARGIN
    hh, ww = grays[0].shape
    cx0 = max(0, int(p0[..., 0].min() - reach)) // _ALIGN * _ALIGN
    cy0 = max(0, int(p0[..., 1].min() - reach)) // _ALIGN * _ALIGN
    crop = (
        slice(cy0, min(hh, int(p0[..., 1].max() + reach) + 2)),
        slice(cx0, min(ww, int(p0[..., 0].max() + reach) + 2)),
    )
    p0 -= np.float32([cx0, cy0])
    g0 = grays[0][crop]
    p1, ok, eig = _lk(g0, grays[1][crop], p0, d)
    base = p0.reshape(-1, 2).astype(np.float64)
    disp = p1 - base
    # A window with no texture gives LK nothing to hold on to (a car's roof: where it
    # ends up hangs on rounding): such a point keeps the dense flow's displacement.
    flat = eig < _FLAT
    disp[flat] = d[flat]
    ok |= flat
    if before is not None:
        pb, okb, _ = _lk(g0, before[0][crop], p0, -d * np.float32(ratio))
        back = pb - base
        back[flat] = -d[flat] * ratio
        okb |= flat
        # where the point moved alike over both intervals (it was there in the frame
        # before, not uncovered since)
        steady = ok & okb & (np.hypot(*(disp + back / ratio).T) <= 0.5 + 0.5 * np.hypot(*disp.T))
        centred = (disp - back) / (1.0 + ratio)
        centred -= cam
    disp -= cam
    out: list[tuple[NDArray[np.float64], NDArray[np.float64]] | None] = []
    start = 0
    for c in counts:
        sel = slice(start, start + c)
        start += c
        good = disp[sel][ok[sel]]
        if before is not None and steady[sel].sum() >= max(3, len(good) // 2):
            good = centred[sel][steady[sel]]
        out.append((good[:, 0], good[:, 1]) if len(good) >= 3 else None)
    return out


@functools.lru_cache(maxsize=256)
def _spread(n: int) -> NDArray[np.intp]:
    """:data:`_MAX_POINTS` indices spread evenly over ``range(n)`` (read-only)."""
    keep = np.linspace(0, n - 1, _MAX_POINTS).round().astype(int)
    keep.flags.writeable = False
    return keep


def _camera_at(camera: CameraMotion | None, pts: NDArray[np.float32]) -> NDArray[np.float64]:
    """The displacement ``camera`` gives points (N, 2) of frame 0, px per pair; zeros
    without one."""
    if camera is None:
        return np.zeros((len(pts), 2))
    m = np.asarray(camera.matrix, dtype=np.float64)
    p = np.column_stack([pts.astype(np.float64), np.ones(len(pts))]) @ m.T
    return p[:, :2] / p[:, 2:3] - pts


def _lk(
    a: NDArray[np.uint8], b: NDArray[np.uint8], q: NDArray[np.float32], d: NDArray[np.float32]
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float32]]:
    """Points ``q`` of ``a`` tracked into ``b`` from the guess ``q + d``: where they are
    in ``b`` (N, 2), which were found, and the texture of their windows (the smaller
    eigenvalue of the gradients' matrix per window pixel, OpenCV's scale)."""
    guess = q + d.reshape(-1, 1, 2)
    q1, status, eig = cv2.calcOpticalFlowPyrLK(a, b, q, guess, **_LK)
    return q1.reshape(-1, 2).astype(np.float64), status.ravel() == 1, eig.ravel()
