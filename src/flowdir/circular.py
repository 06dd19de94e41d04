"""Circular statistics of directions, computed on vectors.

A magnitude-weighted circular mean of directions is the direction of the vector
sum, so everything here sums components and lets :mod:`flowdir.motion` turn the
result into an angle. That keeps wrap-around right by construction: the mean of
179° and −179° is 180°, because (cos 179° + cos −179°, sin 179° + sin −179°)
points left.

References
----------
K. V. Mardia and P. E. Jupp, *Directional Statistics*, Wiley 2000: mean
resultant length (§2.3.1), circular standard deviation sqrt(−2 ln R) (§2.3.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import motion
from .motion import FlowdirError

__all__ = [
    "CircularMean",
    "Histogram",
    "Mode",
    "from_sums",
    "histogram",
    "mean_angle",
    "mean_direction",
    "modes",
    "smooth",
]

Weights = Literal["magnitude", "count"]


@dataclass(frozen=True)
class CircularMean:
    """A weighted circular mean.

    Attributes
    ----------
    direction : float
        Mean direction under ``reference`` in ``units``; NaN when nothing moves or
        the vectors cancel exactly.
    coherence : float
        Mean resultant length R in [0, 1]: 1 when every vector points the same
        way, near 0 when directions are spread evenly.
    spread : float
        Circular standard deviation sqrt(−2 ln R), in ``units`` (inf when R = 0).
    weight : float
        Sum of the weights (pixels for "count", pixels × px for "magnitude").
    count : int
        Number of vectors that took part.
    """

    direction: float
    coherence: float
    spread: float
    weight: float
    count: int
    reference: str
    units: str


def _weights(dx: NDArray, dy: NDArray, weights: Any) -> tuple[NDArray, NDArray, NDArray | None]:
    """Components to sum and their weights' total: (wx, wy, w) with w None for 'magnitude'."""
    if isinstance(weights, str):
        weights = motion._choice("weights", weights, ("magnitude", "count"))
        if weights == "magnitude":  # w·û = d itself
            return dx, dy, None
        mag = np.hypot(dx, dy)
        with np.errstate(divide="ignore", invalid="ignore"):
            return dx / mag, dy / mag, np.ones_like(mag)
    w = np.asarray(weights, dtype=np.float64)
    if w.shape != dx.shape:
        w = np.broadcast_to(w, dx.shape)
    if (~np.isfinite(w) | (w < 0)).any():
        raise FlowdirError("weights must be finite and ≥ 0")
    mag = np.hypot(dx, dy)
    with np.errstate(divide="ignore", invalid="ignore"):
        return w * dx / mag, w * dy / mag, w


def mean_direction(
    dx: ArrayLike,
    dy: ArrayLike,
    *,
    weights: Weights | ArrayLike = "magnitude",
    mask: ArrayLike | None = None,
    noise_floor: float = 0.0,
    reference: str = "right-ccw",
    y_axis: motion.YAxis = "down",
    units: motion.Units = "deg",
) -> CircularMean:
    """Weighted circular mean of the directions of displacements.

    Parameters
    ----------
    dx, dy : array_like
        Displacements in pixels (``dy`` down on screen unless ``y_axis="up"``).
    weights : {"magnitude", "count"} or array_like
        "magnitude" weights each direction by its length (the mean is then the
        direction of the summed displacement), "count" weights all alike, an
        array gives each vector's weight.
    mask : array_like of bool, optional
        Only these vectors take part.
    noise_floor : float
        Vectors no longer than this (px) do not take part (they have no direction).
    reference, y_axis, units
        As in :func:`flowdir.motion.polar`.

    Returns
    -------
    CircularMean

    Examples
    --------
    >>> m = mean_direction([-1, -1], [-0.017455, 0.017455])  # 179° and −179°, y down
    >>> round(m.direction, 3), round(m.coherence, 4)
    (180.0, 0.9998)
    """
    dx = np.asarray(dx, dtype=np.float64).ravel()
    dy = np.asarray(dy, dtype=np.float64).ravel()
    if dx.shape != dy.shape:
        raise FlowdirError(f"dx and dy must have one shape; got {dx.shape} and {dy.shape}")
    keep = np.hypot(dx, dy) > motion._check_floor(noise_floor)
    if mask is not None:
        m = np.asarray(mask, dtype=bool).ravel()
        if m.shape != dx.shape:
            raise FlowdirError(f"mask must have the vectors' shape {dx.shape}; got {m.shape}")
        keep &= m
    w_all = weights if isinstance(weights, str) else np.asarray(weights, float).ravel()
    if not isinstance(w_all, str):
        w_all = np.broadcast_to(w_all, dx.shape)[keep]
    wx, wy, w = _weights(dx[keep], dy[keep], w_all)
    sx, sy = float(wx.sum()), float(wy.sum())
    total = float(np.hypot(dx[keep], dy[keep]).sum() if w is None else w.sum())
    return _summary(sx, sy, total, int(keep.sum()), reference, y_axis, units)


def from_sums(
    sx: float,
    sy: float,
    total: float,
    count: int,
    *,
    reference: str = "right-ccw",
    y_axis: motion.YAxis = "down",
    units: motion.Units = "deg",
) -> CircularMean:
    """The circular mean from summed weighted unit vectors ``(sx, sy)`` and summed weights.

    For magnitude weights ``(sx, sy)`` is simply the summed displacement and
    ``total`` the summed lengths, which lets a caller that already has those skip
    every per-vector step here.
    """
    return _summary(sx, sy, total, count, reference, y_axis, units)


def _angles_weights(
    angles: ArrayLike, weights: ArrayLike | None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Angles and weights as flat float arrays (no weights: all 1), and which to keep:
    a finite angle with a finite, positive weight."""
    a = np.asarray(angles, dtype=np.float64).ravel()
    w = (
        np.ones_like(a)
        if weights is None
        else np.broadcast_to(np.asarray(weights, float).ravel(), a.shape)
    )
    return a, w, np.isfinite(a) & np.isfinite(w) & (w > 0)


def _summary(
    sx: float, sy: float, total: float, count: int, reference: str, y_axis: str, units: str
) -> CircularMean:
    r = math.hypot(sx, sy) / total if total > 0 else 0.0
    r = min(r, 1.0)  # rounding can push a perfect alignment a hair above 1
    if r <= 1e-12:  # the vectors cancel (to rounding): no mean direction
        r, direction, spread = 0.0, math.nan, math.inf
    else:
        direction = float(motion.direction(sx, sy, reference=reference, y_axis=y_axis, units=units))
        spread = math.sqrt(-2.0 * math.log(r))
        if units == "deg":
            spread = float(motion.to_degrees(spread, "rad"))
    return CircularMean(
        direction, r, spread, total, count, motion._reference(reference).name, units
    )


def mean_angle(
    angles: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    reference: str = "right-ccw",
    units: motion.Units = "deg",
) -> CircularMean:
    """Weighted circular mean of angles (e.g. a direction over time). NaNs are skipped.

    Examples
    --------
    >>> round(mean_angle([170, -170, 180]).direction, 6)
    180.0
    """
    a, w, keep = _angles_weights(angles, weights)
    ux, uy = motion.unit_vector(a[keep], reference=reference, units=units)
    wk = w[keep]
    sx, sy = float(np.sum(wk * ux)), float(np.sum(wk * uy))
    return _summary(sx, sy, float(wk.sum()), int(keep.sum()), reference, "down", units)


def smooth(
    angles: ArrayLike,
    window: int,
    *,
    weights: ArrayLike | None = None,
    reference: str = "right-ccw",
    units: motion.Units = "deg",
) -> NDArray[np.float64]:
    """Centred moving circular mean of a series of angles over ``window`` samples.

    Averages unit vectors, so a series that crosses ±180° stays smooth instead of
    jumping through 0°. NaN samples (no motion) are skipped; a window with no
    defined sample gives NaN.
    """
    if not isinstance(window, int) or window < 1:
        raise FlowdirError(f"window must be a whole number ≥ 1 of samples; got {window!r}")
    a = np.asarray(angles, dtype=np.float64).ravel()
    w = np.ones_like(a) if weights is None else np.asarray(weights, float).ravel().copy()
    ok = np.isfinite(a) & np.isfinite(w)
    w = np.where(ok, w, 0.0)
    ux, uy = motion.unit_vector(np.where(ok, a, 0.0), reference=reference, units=units)
    kernel = np.ones(window)
    sx = np.convolve(w * ux, kernel, mode="same")
    sy = np.convolve(w * uy, kernel, mode="same")
    sw = np.convolve(w, kernel, mode="same")
    out = np.asarray(motion.direction(sx, sy, reference=reference, units=units), dtype=float)
    out[(sw <= 0) | (np.hypot(sx, sy) <= 1e-12 * np.maximum(sw, 1e-300))] = np.nan
    return out


@dataclass(frozen=True)
class Histogram:
    """Direction histogram: bin ``k`` is centred on ``centers[k]`` (reference, units)."""

    centers: NDArray[np.float64]
    values: NDArray[np.float64]
    width: float
    weights: str
    reference: str
    units: str

    @property
    def fractions(self) -> NDArray[np.float64]:
        total = self.values.sum()
        return self.values / total if total > 0 else np.zeros_like(self.values)


def histogram(
    dx: ArrayLike,
    dy: ArrayLike,
    *,
    bins: int = 16,
    weights: Weights = "magnitude",
    mask: ArrayLike | None = None,
    noise_floor: float = 0.0,
    reference: str = "right-ccw",
    y_axis: motion.YAxis = "down",
    units: motion.Units = "deg",
) -> Histogram:
    """Histogram of directions, bins centred on 0°, 360°/bins, … (HOOF-style).

    Parameters
    ----------
    bins : int
        Number of equal sectors; the first is centred on the reference's 0°.
    weights : {"magnitude", "count"}
        Sum of lengths (px) or number of vectors per sector.

    References
    ----------
    R. Chaudhry et al., "Histograms of oriented optical flow and Binet-Cauchy kernels on
    nonlinear dynamical systems for the recognition of human actions", CVPR 2009.
    """
    if not isinstance(bins, int) or bins < 1:
        raise FlowdirError(f"bins must be a whole number ≥ 1; got {bins!r}")
    weights = motion._choice("weights", weights, ("magnitude", "count"))
    spd, ang, mov = motion.polar(
        np.asarray(dx).ravel(),
        np.asarray(dy).ravel(),
        reference=reference,
        y_axis=y_axis,
        angle_range="unsigned",
        units="deg",
        noise_floor=noise_floor,
    )
    keep = np.asarray(mov, bool)
    if mask is not None:
        keep &= np.asarray(mask, bool).ravel()
    width = 360.0 / bins
    idx = np.floor((ang[keep] + width / 2) / width).astype(np.int64) % bins
    w = spd[keep].astype(np.float64) if weights == "magnitude" else None
    values = np.bincount(idx, weights=w, minlength=bins).astype(np.float64)
    centers = np.arange(bins) * width
    centers = np.where(centers > 180, centers - 360, centers)  # signed, like directions
    if units == "rad":
        centers, width = motion.to_radians(centers, "deg"), float(motion.to_radians(width, "deg"))
    return Histogram(centers, values, width, weights, motion._reference(reference).name, units)


@dataclass(frozen=True)
class Mode:
    """One direction mode: its circular mean ``direction`` (reference, units), the
    ``share`` of the total weight it holds (0..1) and its ``coherence`` (resultant
    length of its members)."""

    direction: float
    share: float
    coherence: float


#: Least share of the weight a direction mode must hold (:func:`modes`).
MODE_MIN_SHARE = 0.15
#: Least separation between two modes, degrees (:func:`modes`).
MODE_MIN_SEPARATION = 45.0


def modes(
    angles: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    reference: str = "right-ccw",
    units: motion.Units = "deg",
    bins: int = 72,
    bandwidth: float = 12.0,
    min_share: float = MODE_MIN_SHARE,
    min_separation: float = MODE_MIN_SEPARATION,
    max_modes: int = 4,
) -> list[Mode]:
    """The direction modes of weighted angles, largest share first (NaNs skipped).

    A weighted circular histogram (``bins`` bins) is smoothed with a wrapped
    Gaussian of σ = ``bandwidth`` degrees; its local maxima are the candidate
    modes. Every angle belongs to its nearest candidate; a candidate whose share
    of the weight is below ``min_share`` (15 %), or that lies within
    ``min_separation`` (45°) of a larger one, gives its angles to the rest, until
    every mode holds ≥ 15 % and is ≥ 45° from every other. A mode's direction is
    the circular mean of its angles (so it is not quantised to the bins). Two
    opposite streams of 50 % each give two modes at their true directions; one
    stream, however spread, gives one; nothing (all NaN or zero weight) gives [].

    Examples
    --------
    >>> ms = modes([88, 90, 90, 92, -92, -90, -88])
    >>> [(round(m.direction), round(m.share, 2)) for m in ms]
    [(90, 0.57), (-90, 0.43)]
    >>> len(modes([80, 85, 90, 95, 100, 110]))
    1
    """
    a, w, keep = _angles_weights(angles, weights)
    if not keep.any():
        return []
    ux, uy = motion.unit_vector(a[keep], reference=reference, units=units)
    wk = w[keep]
    total = float(wk.sum())
    # positions on the circle (image axes, radians): only the histogram uses them
    theta = np.mod(np.arctan2(uy, ux), 2 * np.pi)
    width = 2 * np.pi / bins
    idx = np.minimum((theta / width).astype(int), bins - 1)
    hist = np.bincount(idx, weights=wk, minlength=bins)
    sig = math.radians(bandwidth) / width  # in bins
    half = min(int(math.ceil(3 * sig)), bins // 2)
    off = np.arange(-half, half + 1)
    kern = np.exp(-0.5 * (off / max(sig, 1e-9)) ** 2)
    # the wrapped smoothing as sums of shifted slices of the wrapped histogram: the
    # np.roll(hist, o) terms, added in the same order (so the same sums), without a roll
    wrapped = np.concatenate([hist[bins - half :], hist, hist[:half]])
    sm = np.zeros(bins)
    for o, kv in zip(off, kern, strict=True):
        sm += kv * wrapped[half - o : half - o + bins]
    peaks = np.flatnonzero((sm > 0) & (sm >= np.roll(sm, 1)) & (sm > np.roll(sm, -1))).tolist()
    if not peaks:
        peaks = [int(np.argmax(sm))]
    centers = [(i + 0.5) * width for i in peaks]
    sep = math.radians(min_separation)

    def assign(cs: list[float]) -> NDArray[np.intp]:
        # The nearest centre is one of the two that enclose an angle on the circle:
        # found by a binary search among the sorted centres, then the circular distance
        # (one subtraction: theta and the centres are in [0, 2π)) to those two alone,
        # the lower index on a tie, as an argmin over every centre would choose.
        c = np.asarray(cs)
        if c.size == 1:
            return np.zeros(theta.size, np.intp)
        order = np.argsort(c, kind="stable")
        pos = np.searchsorted(c[order], theta)
        lo, hi = order[pos - 1], order[pos % c.size]  # pos − 1 = −1 wraps to the last
        dl = np.abs(theta - c[lo])
        dl = np.minimum(dl, 2 * np.pi - dl)
        dh = np.abs(theta - c[hi])
        dh = np.minimum(dh, 2 * np.pi - dh)
        return np.where(dh < dl, hi, np.where(dl < dh, lo, np.minimum(lo, hi)))

    wux, wuy = wk * ux, wk * uy  # the members' weighted unit vectors, for their means
    while True:
        lab = assign(centers)
        share = np.bincount(lab, weights=wk, minlength=len(centers)) / total
        # means of the members: the centres move to the data
        cx = np.bincount(lab, weights=wux, minlength=len(centers))
        cy = np.bincount(lab, weights=wuy, minlength=len(centers))
        centers = [
            float(np.mod(math.atan2(y, x), 2 * np.pi)) if (x or y) else c
            for x, y, c in zip(cx, cy, centers, strict=True)
        ]
        if len(centers) == 1:
            break
        order = np.argsort(share)
        drop = None
        for i in order:  # the smallest offender goes first
            near = any(
                j != i
                and share[j] >= share[i]
                and abs(math.remainder(centers[i] - centers[j], 2 * np.pi)) < sep
                for j in range(len(centers))
            )
            if share[i] < min_share or near:
                drop = int(i)
                break
        if drop is None and len(centers) <= max_modes:
            break
        if drop is None:
            drop = int(order[0])
        del centers[drop]
    lab = assign(centers)
    out = []
    for k in range(len(centers)):
        m = lab == k
        mk = wk[m]
        if not m.any():
            continue
        c = _summary(
            float(mk @ ux[m]),
            float(mk @ uy[m]),
            float(mk.sum()),
            int(m.sum()),
            reference,
            "down",
            units,
        )
        out.append(Mode(c.direction, float(mk.sum()) / total, c.coherence))
    return sorted(out, key=lambda m: -m.share)
