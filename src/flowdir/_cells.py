"""Arithmetic the evidence grid shares: cell coordinates, BLAS-free dot products and
Gram matrices, and the trimmed noise σ with its floor :data:`MIN_NOISE`.

Used by :mod:`flowdir.camera` (the camera's sway and translation, fitted on the
frames) and :mod:`flowdir.moving` (the motion evidence). Cells are those of a
(reduced) frame, image axes: x right, y down; gray levels for σ.
"""

from __future__ import annotations

import functools
import math
import threading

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
    return float(np.sqrt(np.mean(inside * inside)) / _TRIM_FACTOR)


def _every(a: NDArray, s: int, shape: tuple[int, int]) -> NDArray[np.float32]:
    """``a[::s, ::s]`` as a contiguous float32 array of ``shape``: at an integer ratio
    INTER_NEAREST reads pixel s·j exactly, several times faster than numpy's strided copy."""
    h, w = shape
    if s > 1 and a.shape == (h * s, w * s) and a.dtype == np.float32:
        return cv2.resize(a, (w, h), interpolation=cv2.INTER_NEAREST)
    return np.ascontiguousarray(a[::s, ::s], np.float32)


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
            h, w = self.shape
            s = self.step * k
            shape = (-(-h // k), -(-w // k))
            gx = _every(np.asarray(self.dx), s, shape)
            gy = _every(np.asarray(self.dy), s, shape)
            if self.step > 1:
                gx *= self._scale
                gy *= self._scale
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
        s = self.step
        sl = (slice(y0 * s, y1 * s, s * k), slice(x0 * s, x1 * s, s * k))
        gx = np.asarray(self.dx[sl], np.float32) * self._scale
        gy = np.asarray(self.dy[sl], np.float32) * self._scale
        return gx, gy, None if self._valid is None else self._valid[sl]
