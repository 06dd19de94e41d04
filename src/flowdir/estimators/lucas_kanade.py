"""Sparse pyramidal Lucas–Kanade tracks on detected features, and a dense field from them.

:func:`track_features` is the public sparse API: Shi–Tomasi corners (or your own
points) tracked from ``frame0`` to ``frame1`` with ``cv2.calcOpticalFlowPyrLK``,
each with a status and an error. :func:`lucas_kanade` densifies the good tracks by
edge-aware interpolation (EPIC) for the registry's dense ``lucas-kanade`` method.

Points are (x, y) in pixels, x to the right and y **down**, pixel centres at integers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import motion
from ..motion import FlowdirError
from ._frames import prepare_pair
from .opencv import Flow, cached, call_opencv

__all__ = ["Tracks", "lucas_kanade", "track_features"]


@dataclass(frozen=True)
class Tracks:
    """Feature tracks from frame0 to frame1.

    Attributes
    ----------
    points0, points1 : ndarray of float32, shape (N, 2)
        (x, y) positions in frame0 and frame1, px; y down.
    status : ndarray of bool, shape (N,)
        True where the track was found (and passed the forward–backward check when
        one was asked for). Positions of failed tracks are meaningless.
    error : ndarray of float32, shape (N,)
        OpenCV's track error: mean absolute intensity difference over the window
        (gray levels, 0..255).
    fb_error : ndarray of float32, shape (N,), or None
        Distance (px) between a point and its forward-then-backward track, when the
        check was run.
    dt : float or None
        Seconds between the frames; None means per frame.
    """

    points0: NDArray[np.float32]
    points1: NDArray[np.float32]
    status: NDArray[np.bool_]
    error: NDArray[np.float32]
    fb_error: NDArray[np.float32] | None = None
    dt: float | None = None

    def __len__(self) -> int:
        return len(self.points0)

    @property
    def dx(self) -> NDArray[np.float32]:
        """Displacement to the right, px."""
        return self.points1[:, 0] - self.points0[:, 0]

    @property
    def dy(self) -> NDArray[np.float32]:
        """Displacement downwards, px."""
        return self.points1[:, 1] - self.points0[:, 1]

    def good(self) -> Tracks:
        """Only the tracks whose status is True."""
        s = self.status
        fb = None if self.fb_error is None else self.fb_error[s]
        return Tracks(self.points0[s], self.points1[s], s[s], self.error[s], fb, self.dt)

    def motion(self, **kwargs: Any) -> motion.Motion:
        """Velocity, speed and direction of every track (see :func:`flowdir.motion.compute`).

        Takes ``reference``, ``angle_range``, ``units``, ``noise_floor``, ``sigma_px``.
        Tracks are in image axes (y down).
        """
        return motion.compute(self.dx, self.dy, dt=self.dt, **kwargs)


def _points(points: ArrayLike) -> NDArray[np.float32]:
    try:
        p = np.asarray(points, dtype=np.float32)
    except (TypeError, ValueError):
        raise FlowdirError("points must be an (N, 2) array of (x, y) pixel positions") from None
    if p.ndim == 3 and p.shape[1] == 1:
        p = p[:, 0]
    if p.ndim != 2 or p.shape[1] != 2:
        raise FlowdirError(f"points must have shape (N, 2) of (x, y); got {p.shape}")
    if not np.isfinite(p).all():
        raise FlowdirError("points must be finite")
    return np.ascontiguousarray(p)


def _track(
    a: NDArray[np.uint8],
    b: NDArray[np.uint8],
    points: NDArray[np.float32] | None,
    *,
    max_corners: int,
    quality_level: float,
    min_distance: float,
    block_size: int,
    win_size: int,
    max_level: int,
    iterations: int,
    epsilon: float,
    fb_threshold: float | None,
) -> Tracks:
    if points is None:
        found = call_opencv(
            "lucas-kanade",
            lambda: cv2.goodFeaturesToTrack(
                a, max_corners, quality_level, min_distance, blockSize=block_size
            ),
        )
        points = np.zeros((0, 2), np.float32) if found is None else found.reshape(-1, 2)
    if len(points) == 0:
        empty = np.zeros((0, 2), np.float32)
        fb = np.zeros(0, np.float32) if fb_threshold is not None else None
        return Tracks(empty, empty.copy(), np.zeros(0, bool), np.zeros(0, np.float32), fb)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, iterations, epsilon)
    win = (win_size, win_size)

    def lk(src: NDArray, dst: NDArray, p: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        q, st, err = call_opencv(
            "lucas-kanade",
            lambda: cv2.calcOpticalFlowPyrLK(
                src,
                dst,
                p.reshape(-1, 1, 2),
                None,
                winSize=win,
                maxLevel=max_level,
                criteria=criteria,
            ),
        )
        return q.reshape(-1, 2), st.reshape(-1).astype(bool), err.reshape(-1).astype(np.float32)

    p1, status, err = lk(a, b, points)
    fb_err = None
    if fb_threshold is not None:
        back, st_back, _ = lk(b, a, p1)
        fb_err = np.hypot(*(back - points).T).astype(np.float32)
        status &= st_back & (fb_err <= fb_threshold)
    return Tracks(points, p1.astype(np.float32), status, err, fb_err)


def track_features(
    frame0: Any,
    frame1: Any,
    points: ArrayLike | None = None,
    *,
    dt: float | None = None,
    fps: float | None = None,
    max_corners: int = 1000,
    quality_level: float = 0.01,
    min_distance: float = 7.0,
    block_size: int = 7,
    win_size: int = 21,
    max_level: int = 3,
    iterations: int = 30,
    epsilon: float = 0.01,
    fb_threshold: float | None = None,
) -> Tracks:
    """Track features from ``frame0`` to ``frame1`` with pyramidal Lucas–Kanade.

    Parameters
    ----------
    frame0, frame1 : array_like or path
        Frames of one size (gray or colour; uint8, uint16 or float), or image paths.
    points : array_like, shape (N, 2), optional
        (x, y) positions in frame0 to track, px. Without them Shi–Tomasi corners are
        detected (``max_corners``, ``quality_level``, ``min_distance``, ``block_size``).
    dt, fps : float, optional
        Time between the frames (s) or the frame rate, for :meth:`Tracks.motion`.
    max_corners : int
        At most this many detected corners.
    quality_level : float
        Corners weaker than this fraction of the strongest are dropped.
    min_distance : float
        Minimum distance between detected corners, px.
    block_size : int
        Corner detection window, px.
    win_size : int
        Lucas–Kanade window side, px.
    max_level : int
        Pyramid levels above the full image (0: no pyramid).
    iterations, epsilon : int, float
        Stop after this many iterations or when a step is shorter than ``epsilon`` px.
    fb_threshold : float, optional
        Also track back from frame1 and fail tracks that return farther than this (px).

    Returns
    -------
    Tracks

    References
    ----------
    J.-Y. Bouguet, "Pyramidal implementation of the Lucas Kanade feature tracker",
    Intel, 2000; J. Shi, C. Tomasi, "Good features to track", CVPR 1994.

    Examples
    --------
    >>> import numpy as np
    >>> from flowdir import evaluate
    >>> a = evaluate.texture((96, 96), seed=2)
    >>> b = evaluate.fourier_shift(a, 1.5, -0.5)
    >>> t = track_features(a, b).good()
    >>> round(float(np.median(t.dx)), 1), round(float(np.median(t.dy)), 1)
    (1.5, -0.5)
    """
    step = motion.resolve_dt(dt, fps)
    a, b = prepare_pair(frame0, frame1)
    pts = None if points is None else _points(points)
    t = _track(
        a,
        b,
        pts,
        max_corners=max_corners,
        quality_level=quality_level,
        min_distance=min_distance,
        block_size=block_size,
        win_size=win_size,
        max_level=max_level,
        iterations=iterations,
        epsilon=epsilon,
        fb_threshold=fb_threshold,
    )
    return Tracks(t.points0, t.points1, t.status, t.error, t.fb_error, step)


def lucas_kanade(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    *,
    max_corners: int = 2000,
    quality_level: float = 0.01,
    min_distance: float = 5.0,
    block_size: int = 7,
    win_size: int = 21,
    max_level: int = 3,
    iterations: int = 30,
    epsilon: float = 0.01,
    fb_threshold: float = 1.0,
    neighbours: int = 128,
) -> tuple[Flow, NDArray[np.bool_] | None]:
    """A dense field from Lucas–Kanade tracks of detected features (EPIC interpolation).

    Parameters
    ----------
    frame0, frame1 : ndarray of uint8, shape (H, W)
    max_corners, quality_level, min_distance, block_size, win_size, max_level, iterations, epsilon
        As in :func:`track_features`.
    fb_threshold : float
        Tracks that do not come back within this many px are not interpolated.
    neighbours : int
        Tracks each pixel's locally affine fit uses.

    Returns
    -------
    flow : ndarray of float32, shape (H, W, 2)
    valid : ndarray of bool or None
        None, or all False when no feature could be tracked (the flow is then zero).

    References
    ----------
    J. Revaud, P. Weinzaepfel, Z. Harchaoui, C. Schmid, "EpicFlow: Edge-Preserving
    Interpolation of Correspondences for Optical Flow", CVPR 2015.
    """
    t = _track(
        frame0,
        frame1,
        None,
        max_corners=max_corners,
        quality_level=quality_level,
        min_distance=min_distance,
        block_size=block_size,
        win_size=win_size,
        max_level=max_level,
        iterations=iterations,
        epsilon=epsilon,
        fb_threshold=fb_threshold,
    ).good()
    h, w = frame0.shape[:2]
    if len(t) < 3:
        return np.zeros((h, w, 2), np.float32), np.zeros((h, w), bool)
    k = min(neighbours, len(t))

    def make() -> Any:
        obj = cv2.ximgproc.createEdgeAwareInterpolator()
        obj.setK(k)
        return obj

    interp = cached(("epic", k), make)
    bgr0 = cv2.cvtColor(frame0, cv2.COLOR_GRAY2BGR)
    bgr1 = cv2.cvtColor(frame1, cv2.COLOR_GRAY2BGR)
    flow = call_opencv(
        "lucas-kanade",
        lambda: interp.interpolate(bgr0, t.points0, bgr1, t.points1, None),
    )
    return np.asarray(flow, np.float32), None
