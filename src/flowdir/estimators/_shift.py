"""The dominant translation between two frames: phase-correlation peaks, checked.

The large-displacement stage (:mod:`flowdir.estimators.large`) seeds its coarse DIS
run with the frames' dominant translation. :func:`cv2.phaseCorrelate` returns only the
highest peak of the correlation surface, and on reduced copies of textured frames a
spurious peak near zero shift (the window and the low frequencies that survive the
reduction correlate with themselves) is often as high as the true one: a 640×480
texture shifted by (83, −48) px read (−11, −16) px at 1/8 size and a shift of
(111, −64) px read (−7, −4) at 1/4, while a rounding of the frames flipped the result
between the two. So the candidates are the few highest peaks and the best places of
a central crop of the first frame in the second (:func:`cv2.matchTemplate`, two crop
sizes: the smaller reaches further), each checked by the normalised cross-correlation
of the overlap it implies, and the best one is kept. On that texture, clipped to 8 bits
and reduced 4 or 8 times, the peak alone found 64 px shifts in 12 of 12 directions but
96 px ones in 4, the half-size crop 96 px in 12 and 128 px in 10.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

#: Candidate peaks checked (the highest local maxima of the correlation surface).
PEAKS = 6

#: Central crops searched for by template matching, as shares of the frame's sides.
CROPS = (0.5, 0.3)

#: Least overlap (share of the frame) for a candidate shift to be judged at all: a
#: shift that leaves a sliver is not the motion of the frame.
MIN_OVERLAP = 0.25


def _surface(a: NDArray[np.float32], b: NDArray[np.float32]) -> NDArray[np.float64]:
    """Phase-correlation surface; its peak at (dy, dx) is the motion of a's content in b."""
    win = cv2.createHanningWindow(a.shape[::-1], cv2.CV_32F)
    fa = np.fft.rfft2(a * win)
    fb = np.fft.rfft2(b * win)
    cross = np.conj(fa) * fb
    cross /= np.abs(cross) + 1e-9
    return np.fft.irfft2(cross, s=a.shape)


def _peaks(r: NDArray[np.float64], k: int) -> list[tuple[float, float, float]]:
    """The k highest local maxima of a wrapped surface: (dx, dy, height), sub-pixel."""
    h, w = r.shape
    padded = np.pad(r, 1, mode="wrap").astype(np.float32)
    local = cv2.dilate(padded, np.ones((3, 3), np.uint8))[1:-1, 1:-1]
    ys, xs = np.nonzero(r >= local)
    order = np.argsort(r[ys, xs])[::-1][:k]
    out = []
    for y, x in zip(ys[order], xs[order], strict=True):
        # 3×3 centroid for the sub-pixel position, as cv2.phaseCorrelate does
        win = padded[y : y + 3, x : x + 3].astype(np.float64)
        win = np.clip(win, 0.0, None)
        s = win.sum() or 1.0
        fy = y + float((win.sum(1) * (-1, 0, 1)).sum() / s)
        fx = x + float((win.sum(0) * (-1, 0, 1)).sum() / s)
        # wrapped positions past the middle are negative shifts
        dx = fx - w if fx > w / 2 else fx
        dy = fy - h if fy > h / 2 else fy
        out.append((dx, dy, float(r[y, x])))
    return out


def _template_shift(
    a: NDArray[np.float32], b: NDArray[np.float32], share: float
) -> tuple[float, float, float] | None:
    """Where a's central crop (``share`` of each side) sits best in b: (dx, dy, score)."""
    h, w = a.shape
    th, tw = max(8, round(h * share)), max(8, round(w * share))
    if th >= h or tw >= w:
        return None
    y0, x0 = (h - th) // 2, (w - tw) // 2
    res = cv2.matchTemplate(b, a[y0 : y0 + th, x0 : x0 + tw], cv2.TM_CCOEFF_NORMED)
    _, score, _, (x, y) = cv2.minMaxLoc(res)
    return float(x - x0), float(y - y0), float(score)


def _overlap_ncc(a: NDArray[np.float32], b: NDArray[np.float32], dx: float, dy: float) -> float:
    """Normalised cross-correlation of a and b where a's content lands in b moved by
    (dx, dy); −1 when they overlap on less than :data:`MIN_OVERLAP` of the frame."""
    h, w = a.shape
    ix, iy = round(dx), round(dy)
    if (w - abs(ix)) * (h - abs(iy)) < MIN_OVERLAP * w * h:
        return -1.0
    pa = a[max(0, -iy) : h - max(0, iy), max(0, -ix) : w - max(0, ix)]
    pb = b[max(0, iy) : h + min(0, iy), max(0, ix) : w + min(0, ix)]
    pa = pa - pa.mean()
    pb = pb - pb.mean()
    den = float(np.sqrt((pa * pa).sum() * (pb * pb).sum()))
    return float((pa * pb).sum() / den) if den > 0 else -1.0


def dominant_shift(
    frame0: NDArray[np.uint8], frame1: NDArray[np.uint8], *, peaks: int = PEAKS
) -> tuple[float, float, float]:
    """Dominant translation from ``frame0`` to ``frame1``, checked among several peaks.

    Parameters
    ----------
    frame0, frame1 : ndarray, shape (H, W)
        Gray frames of one size (any real dtype), usually reduced copies.
    peaks : int
        Highest local maxima of the phase-correlation surface to check; zero shift and
        the template matches of :data:`CROPS` are always checked too.

    Returns
    -------
    dx, dy : float
        Pixels of the given frames that the content moved (x right, y down).
    ncc : float
        Normalised cross-correlation of the overlap at that shift (1 = identical).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> a = rng.random((120, 160)).astype(np.float32)
    >>> b = np.roll(a, (-12, 21), axis=(0, 1))  # content moves 21 px right, 12 up
    >>> dx, dy, ncc = dominant_shift(a, b)
    >>> round(dx), round(dy), ncc > 0.9
    (21, -12, True)
    """
    a = np.asarray(frame0, np.float32)
    b = np.asarray(frame1, np.float32)
    candidates = [(0.0, 0.0, 0.0), *_peaks(_surface(a, b), peaks)]
    candidates += [c for share in CROPS if (c := _template_shift(a, b, share)) is not None]
    scored = [(_overlap_ncc(a, b, dx, dy), dx, dy) for dx, dy, _ in candidates]
    ncc, dx, dy = max(scored)
    return dx, dy, ncc
