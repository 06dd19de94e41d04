"""Arithmetic the evidence grid shares: cell coordinates, BLAS-free dot products and
Gram matrices, and the trimmed noise σ with its floor :data:`MIN_NOISE`.

Used by :mod:`flowdir.camera` (the camera's sway and translation, fitted on the
frames) and :mod:`flowdir.moving` (the motion evidence, and :func:`_local_movers`:
small movers whose own displacement, not the dense flow, explains their change).
Cells are those of a (reduced) frame, image axes: x right, y down; gray levels for σ.
"""

from __future__ import annotations

import functools
import math
import threading
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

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


_local = threading.local()


def _scratch(i: int, shape: tuple[int, ...], dtype: type = np.float32) -> NDArray:
    """Scratch array number ``i`` of ``shape``, this thread's own, reused across calls:
    a fresh 300 kB temporary costs its page faults on every pair (often more than the
    arithmetic). Never handed to a caller, never kept across a call."""
    bufs = _local.__dict__.setdefault("bufs", {})
    key = (i, np.dtype(dtype).char)
    n = math.prod(shape)
    b = bufs.get(key)
    if b is None or b.size < n:
        b = bufs[key] = np.empty(n, dtype)
    return b[:n].reshape(shape)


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


def _median(v: NDArray[np.float32]) -> float:
    """``np.median`` of a finite 1-D float32 array, bit for bit (the middle value, or
    the float32 mean of the middle two), without its NaN checks and dispatch."""
    n = v.size
    h = n // 2
    if n % 2:
        return float(np.partition(v, h)[h])
    part = np.partition(v, (h - 1, h))
    return float(np.float32(part[h - 1] + part[h]) / np.float32(2.0))


def _trimmed_sigma(d: NDArray[np.float32]) -> float:
    """σ of Gaussian noise from the RMS of the 90 % smallest |d| (movers are the rest)."""
    return _trimmed_sigma_of(d[::4, ::4] if d.ndim == 2 else d[::4])  # every 16th: plenty


def _trimmed_sigma_of(d: NDArray[np.float32]) -> float:
    """:func:`_trimmed_sigma` of a sample already taken: every value of ``d`` is read."""
    a = np.abs(d).ravel()
    if a.size == 0:
        return MIN_NOISE
    k = max(int(_TRIM * a.size) - 1, 0)
    q = np.partition(a, k)[k]
    inside = a[a <= q]
    return float(np.sqrt(_mean32(inside * inside)) / _TRIM_FACTOR)


def _mean32(a: NDArray[np.float32]) -> np.float32:
    """``a.mean()`` of a non-empty float32 array, bit for bit, without its dispatch
    (numpy's own steps: the float32 pairwise ``add.reduce``, divided by the count in
    float64, rounded to float32)."""
    if a.dtype != np.float32:
        return a.mean()
    return np.float32(float(np.add.reduce(a, axis=None)) / a.size)


def _every(a: NDArray, s: int, scale: np.float32 | None) -> NDArray[np.float32]:
    """``a[::s, ::s]`` (times ``scale``, exact: a power of two) as a new contiguous
    float32 array, in one strided pass (a full-resolution flow is read cold from
    memory: numpy's strided read of the rows it needs beats INTER_NEAREST's resize
    followed by a separate scaling pass)."""
    sub = a[::s, ::s]
    if scale is None:
        return np.array(sub, np.float32)
    if sub.dtype == np.float32:
        return np.multiply(sub, scale)
    return np.multiply(sub.astype(np.float32), scale)


class FlowGrid:
    """A flow (px per pair, full resolution) read on the evidence grid of ``step``,
    in cells per pair, only where it is asked for.

    The camera decision reads every ``k``-th cell (:meth:`lattice`), the sway a sparse
    sample (:meth:`at`), the evidence the cells that changed (:meth:`window`): on a
    still pair no full-grid copy of the flow is made. Every reading is the dense
    grid's value exactly (pixel step·j, scaled by 1/step, a power of two).
    """

    def __init__(
        self,
        dx: NDArray,
        dy: NDArray,
        valid: NDArray[np.bool_] | None,
        shape: tuple[int, int],
        step: int,
    ) -> None:
        h, w = shape
        fh, fw = np.shape(dx)
        if -(-fh // step) != h or -(-fw // step) != w or np.shape(dy) != (fh, fw):
            raise ValueError(f"flow of shape {np.shape(dx)} does not fit the frames")
        self.dx, self.dy, self.step, self.shape = dx, dy, step, shape
        self._valid = None if valid is None else np.asarray(valid, bool)
        self._scale = np.float32(1 / step)
        self._lat: dict[int, tuple[NDArray, NDArray, NDArray | None]] = {}

    def lattice(self, k: int) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray | None]:
        """(fx, fy, valid) at cells (k·i, k·j); k = 1 is the whole grid."""
        hit = self._lat.get(k)
        if hit is None:
            s = self.step * k
            scale = self._scale if self.step > 1 else None
            gx = _every(np.asarray(self.dx), s, scale)
            gy = _every(np.asarray(self.dy), s, scale)
            v = None if self._valid is None else self._valid[::s, ::s]
            hit = self._lat[k] = (gx, gy, v)
        return hit

    @property
    def valid(self) -> NDArray[np.bool_] | None:
        """The valid cells of the whole grid (None: all)."""
        return None if self._valid is None else self._valid[:: self.step, :: self.step]

    def window(
        self, y0: int, y1: int, x0: int, x1: int, k: int = 1
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray | None]:
        """(fx, fy, valid) of cells (i, j), y0 ≤ i < y1, x0 ≤ j < x1, every k-th each way."""
        if 1 in self._lat or (
            k == 1 and (y1 - y0) * (x1 - x0) > 0.5 * self.shape[0] * self.shape[1]
        ):
            gx, gy, v = self.lattice(1)
            sl = (slice(y0, y1, k), slice(x0, x1, k))
            return gx[sl], gy[sl], None if v is None else v[sl]
        for kk in self._lat:  # a lattice already read holds these cells: the same values
            if k % kk == 0 and y0 % kk == 0 and x0 % kk == 0:
                gx, gy, v = self._lat[kk]
                sl = (
                    slice(y0 // kk, -(-y1 // kk), k // kk),
                    slice(x0 // kk, -(-x1 // kk), k // kk),
                )
                return gx[sl], gy[sl], None if v is None else v[sl]
        s = self.step
        sl = (slice(y0 * s, y1 * s, s * k), slice(x0 * s, x1 * s, s * k))
        gx = np.asarray(self.dx[sl], np.float32) * self._scale
        gy = np.asarray(self.dy[sl], np.float32) * self._scale
        return gx, gy, None if self._valid is None else self._valid[sl]


def _flow_tests(
    m: NDArray[np.bool_],
    rf: NDArray[np.float32],
    rn: NDArray[np.float32],
    fx: NDArray[np.float32],
    fy: NDArray[np.float32],
    cx: Any,
    cy: Any,
    sl: tuple[slice, slice],
    explained: float,
    mf: np.float32,
) -> None:
    """Criteria 2 and 3 of :func:`flowdir.moving.motion_mask` on the cells of ``m``
    (the box ``sl`` of the grid) that passed the first: clears in place those whose
    flow residual ``rf`` is not below ``explained`` × the null residual ``rn``, or
    whose flow (``fx``, ``fy``, cells per pair) is within ``mf`` cells of the null's
    (``cx``, ``cy``: None, scalars or whole-grid arrays).
    """
    e = np.float32(explained)
    cells = m.shape
    if 4 * int(np.count_nonzero(m)) < m.size:
        # few cells pass the first test (a pan's scattered interpolation changes):
        # the other two are asked of those cells alone, each cell's own float32
        # arithmetic as on the whole box
        ii, jj = np.divmod(np.flatnonzero(m), m.shape[1])  # np.nonzero(m), 8x faster
        ok = rf[ii, jj] < rn[ii, jj] * e
        ux, uy = fx[ii, jj], fy[ii, jj]
        if cx is not None:
            ux = ux - (cx[sl][ii, jj] if np.ndim(cx) else cx)
        if cy is not None:
            uy = uy - (cy[sl][ii, jj] if np.ndim(cy) else cy)
        u2 = ux * ux
        u2 += uy * uy
        ok &= u2 > mf * mf
        bad = ~ok
        m[ii[bad], jj[bad]] = False
    else:
        a = _scratch(0, cells)  # (free again: the caller's first-test difference)
        b = np.less(rf, np.multiply(rn, e, out=a), out=_scratch(0, cells, bool))
        m &= b
        ux = fx if cx is None else np.subtract(fx, cx[sl] if np.ndim(cx) else cx, out=a)
        uy = (
            fy
            if cy is None
            else np.subtract(fy, cy[sl] if np.ndim(cy) else cy, out=_scratch(1, cells))
        )
        u2 = np.multiply(ux, ux, out=_scratch(2, cells))
        u2 += np.multiply(uy, uy, out=_scratch(4, cells))
        m &= np.greater(u2, mf * mf, out=b)


def _framed(
    values: NDArray[np.float32], shape: tuple[int, int], sl: tuple[slice, slice]
) -> NDArray[np.float32]:
    """A new ``shape`` array holding ``values`` at ``sl`` and NaN around them (each
    cell written once)."""
    out = np.empty(shape, np.float32)
    out[sl] = values
    (y0, y1), (x0, x1) = (sl[0].start, sl[0].stop), (sl[1].start, sl[1].stop)
    out[:y0] = np.nan
    out[y1:] = np.nan
    out[y0:y1, :x0] = np.nan
    out[y0:y1, x1:] = np.nan
    return out


#: Blobs of changed cells (on the evidence grid) that :func:`_local_movers` examines:
#: at least ``_LOCAL_CELLS[0]`` cells (a 6 × 6 px mover at step 2), at most
#: ``_LOCAL_CELLS[1]`` (of the blob grown by 2: an 80 × 80 px box; larger movers have
#: patches enough for DIS),
#: the ``_LOCAL_CAP`` largest per pair, searched ``_LOCAL_SEARCH`` cells each way
#: (12 px per pair at step 2); a local displacement must be ``_LOCAL_SHIFT`` cells
#: (1 px per pair at step 2) from the null motion.
_LOCAL_CELLS = (9, 1600)
_LOCAL_CAP = 8
_LOCAL_SEARCH = 6
_LOCAL_SHIFT = 0.5


def _local_movers(
    changed: NDArray[np.bool_],
    mask: NDArray[np.bool_],
    ref: NDArray[np.float32],
    f1: NDArray[np.float32],
    r_null: NDArray[np.float32],
    t: np.float32,
    cx: Any,
    cy: Any,
    box: tuple[int, int, int, int],
    window: int,
    explained: float,
) -> None:
    """Confirm small movers that the dense flow smears: adds to ``mask`` in place.

    DIS fits 8 × 8 px patches (16 px for ``fast``, at half resolution): on an object
    not much larger than two patches the flow is an average of object and background,
    does not explain the change, and criterion 2 rejects the object. Here each blob
    of changed cells (criterion 1) that the flow leaves mostly unexplained gets its
    own displacement: the masked SSD of the blob's frame-0 cells (after the brightness
    map) against frame 1, over integer shifts, refined to sub-cell by a parabola per
    axis. The blob's cells move where warping by that one displacement passes the
    same residual test as the flow's (criterion 2) and the displacement differs from
    the null motion by :data:`_LOCAL_SHIFT` cells (criterion 3, stricter than the
    flow's: a re-coded static edge looks like a sub-pixel shift). Compression noise
    rarely survives: no shift of a textured or flat patch explains a change that is
    not a displacement, and :class:`Persistence` still asks for the next pair.
    The cost is that of the blobs alone (a still pair has none).
    """
    x, y, bw, bh = box
    lo, hi = _LOCAL_CELLS
    sub = changed[y : y + bh, x : x + bw]
    # Blobs are labelled on the changed cells grown by 2: a flat object's leading and
    # trailing edges change while its inside does not, and they are one mover.
    # (uint16 labels where they cannot overflow: the same labels and stats, and
    # OpenCV's statistics pass takes a third of its int32 one's time. Each blob holds
    # a 3 × 3 block of the dilation (a box at least 3 cells each way), blocks of
    # distinct blobs do not touch, so their 4 × 4 extensions are disjoint: at most
    # (bh + 1)(bw + 1) / 16 blobs; and never more than bh · bw.)
    few = bh * bw < 65535 or (min(bh, bw) >= 3 and (bh + 1) * (bw + 1) // 16 < 65534)
    ltype = cv2.CV_16U if few else cv2.CV_32S
    n, lab, stats, _ = cv2.connectedComponentsWithStats(
        cv2.dilate(sub.view(np.uint8), np.ones((5, 5), np.uint8)), connectivity=8, ltype=ltype
    )
    if n <= 1:
        return
    areas = stats[1:, cv2.CC_STAT_AREA]
    order = np.argsort(-areas)  # (the same sort: ties keep its order)
    order = (order[(areas[order] >= lo) & (areas[order] <= hi)][:_LOCAL_CAP] + 1).tolist()
    h, w = changed.shape
    bx, by = _base(h, w, 1)
    r = _LOCAL_SEARCH
    rr = window // 2
    kbox = (window, window)
    for i in order:
        x0, y0, ww, hh = stats[i, :4].tolist()
        gy0, gx0 = y + y0, x + x0
        if gy0 == 0 or gx0 == 0 or gy0 + hh == h or gx0 + ww == w:
            # cut by the frame's edge (a mover entering, a shadow reaching in): its
            # match would be against the replicated border; left to the dense flow
            continue
        blob = (lab[y0 : y0 + hh, x0 : x0 + ww] == i) & sub[y0 : y0 + hh, x0 : x0 + ww]
        cell = (slice(gy0, gy0 + hh), slice(gx0, gx0 + ww))
        if np.count_nonzero(mask[cell] & blob) >= 0.5 * np.count_nonzero(blob):
            continue  # the flow explains it: the dense path's (and growth's) business
        # the null's displacement at the blob (cells per pair), where the search centres
        # (at the box's centre: a camera's motion is smooth over a small blob)
        mid = (gy0 + hh // 2, gx0 + ww // 2)
        ncx = 0.0 if cx is None else float(cx[mid] if np.ndim(cx) else cx)
        ncy = 0.0 if cy is None else float(cy[mid] if np.ndim(cy) else cy)
        ix, iy = int(round(ncx)), int(round(ncy))
        tpl = np.ascontiguousarray(ref[cell])
        # The template is the cells whose own difference (not its local mean) changed:
        # the blob's rim is the residual's blur reaching into the background, which
        # matches best unshifted and would pull the minimum to the null motion.
        if ix == 0 and iy == 0 and cx is None:
            moved = f1[cell]
        else:
            moved = _sampled(f1, bx[cell], by[cell], ncx, ncy)
        core = blob & (cv2.absdiff(moved, tpl) > t)
        if np.count_nonzero(core) < lo:
            continue
        # Forward (frame 0's cells found in frame 1) and backward (frame 1's in frame
        # 0, the shift negated) at once: a flat object changes only at its trailing
        # edge (frame 0 shows it, the forward match finds it) and its leading edge
        # (frame 1 shows it, the backward match finds it).
        weight = core.astype(np.float32)
        ssd = cv2.matchTemplate(_around(f1, cell, iy, ix, r), tpl, cv2.TM_SQDIFF, mask=weight)
        back = _around(ref, cell, -iy, -ix, r)
        ssd += cv2.matchTemplate(back, np.ascontiguousarray(f1[cell]), cv2.TM_SQDIFF, mask=weight)[
            ::-1, ::-1
        ]
        j = int(np.argmin(ssd))
        py, px = divmod(j, ssd.shape[1])
        if not (0 < py < ssd.shape[0] - 1 and 0 < px < ssd.shape[1] - 1):
            continue  # no minimum inside the search: not a displacement
        dx = px - r + ix + _vertex(ssd[py, px - 1], ssd[py, px], ssd[py, px + 1])
        dy = py - r + iy + _vertex(ssd[py - 1, px], ssd[py, px], ssd[py + 1, px])
        if (dx - ncx) ** 2 + (dy - ncy) ** 2 < _LOCAL_SHIFT**2:
            continue
        # the same residual test as the flow's, on the blob's box plus the blur's reach
        oy0, oy1 = max(gy0 - rr, 0), min(gy0 + hh + rr, h)
        ox0, ox1 = max(gx0 - rr, 0), min(gx0 + ww + rr, w)
        outer = (slice(oy0, oy1), slice(ox0, ox1))
        wf = _sampled(f1, bx[outer], by[outer], dx, dy)
        inner = (slice(gy0 - oy0, gy0 - oy0 + hh), slice(gx0 - ox0, gx0 - ox0 + ww))
        rd = cv2.blur(cv2.absdiff(wf, ref[outer]), kbox)[inner]
        wb = _sampled(ref, bx[outer], by[outer], -dx, -dy)
        rb = cv2.blur(cv2.absdiff(f1[outer], wb), kbox)[inner]
        rn = r_null[cell]
        e = np.float32(explained)
        # a cell moves where the displacement explains its change one way or the other
        # (the backward warp: the strip the object covers in frame 1)
        ok = ((rn - rd > t) & (rd < rn * e)) | ((rn - rb > t) & (rb < rn * e))
        mask[cell] |= ok & blob


def _sampled(
    img: NDArray[np.float32], bx: NDArray[np.float32], by: NDArray[np.float32], dx: float, dy: float
) -> NDArray[np.float32]:
    """``img`` sampled at the grid ``bx``, ``by`` moved by (dx, dy) (bilinear, edges
    replicated)."""
    return cv2.remap(
        img, bx + np.float32(dx), by + np.float32(dy), cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )  # fmt: skip


def _around(
    img: NDArray[np.float32], cell: tuple[slice, slice], iy: int, ix: int, r: int
) -> NDArray:
    """``img`` on the cells of ``cell`` shifted by (ix, iy) and widened by ``r`` each
    way, the frame's border replicated where the window leaves it."""
    h, w = img.shape
    sy0, sy1 = cell[0].start + iy - r, cell[0].stop + iy + r
    sx0, sx1 = cell[1].start + ix - r, cell[1].stop + ix + r
    if sy0 >= 0 and sx0 >= 0 and sy1 <= h and sx1 <= w:
        return img[sy0:sy1, sx0:sx1]
    ys = np.clip(np.arange(sy0, sy1), 0, h - 1)
    xs = np.clip(np.arange(sx0, sx1), 0, w - 1)
    return np.ascontiguousarray(img[np.ix_(ys, xs)])


def _vertex(a: float, b: float, c: float) -> float:
    """Offset (−0.5..0.5) of the minimum of the parabola through (−1, a), (0, b), (1, c)."""
    den = float(a) - 2.0 * float(b) + float(c)
    return 0.0 if den <= 0 else min(max(0.5 * (float(a) - float(c)) / den, -0.5), 0.5)
