"""Arithmetic the evidence grid shares: cell coordinates, BLAS-free dot products and
Gram matrices, and the trimmed noise σ with its floor :data:`MIN_NOISE`.

Used by :mod:`flowdir.camera` (the camera's sway and translation, fitted on the
frames) and :mod:`flowdir.moving` (the motion evidence). Cells are those of a
(reduced) frame, image axes: x right, y down; gray levels for σ.
"""

from __future__ import annotations

import functools
import math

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
