"""Two frames → which way things moved and how fast: the work behind ``flowdir pair``.

One function, :func:`analyze_pair`, for the CLI, the web API and anyone in Python:
flow (:func:`flowdir.estimators.estimate`), statistics and the direction histogram
(:class:`flowdir.field.FlowField`), velocity through :mod:`flowdir.motion`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from . import circular, motion
from .field import FlowField, FlowStats, Region

__all__ = ["PairAnalysis", "analyze_pair"]


@dataclass
class PairAnalysis:
    """What :func:`analyze_pair` found: the flow, its statistics and direction histogram."""

    flow: FlowField
    stats: FlowStats
    histogram: circular.Histogram
    ms: float
    region: Region | None = None

    def to_dict(self, *, y_axis: motion.YAxis = "down") -> dict[str, Any]:
        """JSON-ready, as ``flowdir pair --json`` prints it.

        ``vx``, ``vy`` are the mean velocity of the moving pixels, with ``vy``
        following ``y_axis`` (directions are on screen and do not change with it).
        """
        s = self.stats
        vx, vy = motion.velocity(s.mean_dx, motion.from_image_y(s.mean_dy, y_axis), dt=self.flow.dt)
        out = s.to_dict()
        out.update(
            vx=float(vx),
            vy=float(vy),
            y_axis=y_axis,
            method=self.flow.method,
            ms=self.ms,
            width=self.flow.shape[1],
            height=self.flow.shape[0],
            dt=self.flow.dt,
            roi=None if self.region is None else self.region.to_dict(),
            histogram={
                "centers_deg": [
                    float(c)
                    for c in motion.to_degrees(self.histogram.centers, self.histogram.units)
                ],
                "fractions": [float(f) for f in self.histogram.fractions],
                "weights": self.histogram.weights,
            },
        )
        return out


def analyze_pair(
    frame0: Any,
    frame1: Any,
    *,
    method: str = "balanced",
    dt: float | None = None,
    fps: float | None = None,
    reference: str = "right-ccw",
    region: Region | None = None,
    camera: str | None = "affine",
    noise_floor: float | None = None,
    consistency: bool = True,
    bins: int = 16,
    **params: Any,
) -> PairAnalysis:
    """Flow between two frames and its direction and speed statistics.

    Parameters
    ----------
    frame0, frame1 : ndarray or path
        See :func:`flowdir.estimators.estimate`.
    method : str
        Preset or method; ``params`` go to it.
    dt, fps : float, optional
        Seconds between the frames, or the frame rate (speeds are per frame without).
    reference : str
        Reference of every direction (see :mod:`flowdir.motion`).
    region : Region, optional
        Only pixels inside it count.
    camera : {"affine", "homography"} or None
        Also split the global (camera) motion from the object motion.
    noise_floor : float, optional
        Still below this displacement, px (default: chosen from the flow).
    consistency : bool
        Forward–backward check: occluded and unreliable pixels are left out (twice the
        flow cost).
    bins : int
        Sectors of the direction histogram.

    Returns
    -------
    PairAnalysis

    Examples
    --------
    >>> from flowdir import evaluate
    >>> a = evaluate.texture((96, 128), seed=1)
    >>> r = analyze_pair(a, evaluate.fourier_shift(a, 2.0, -1.0), fps=10, camera=None)
    >>> round(r.stats.dominant_direction, 1), round(r.stats.speed_median, 1)
    (26.6, 22.4)
    """
    from .estimators import estimate

    t0 = time.perf_counter()
    flow = estimate(
        frame0, frame1, method=method, dt=dt, fps=fps, consistency=consistency, **params
    )
    ms = (time.perf_counter() - t0) * 1e3
    stats = flow.statistics(
        reference=reference, region=region, noise_floor=noise_floor, camera=camera
    )
    hist = flow.histogram(
        bins=bins, reference=reference, region=region, noise_floor=stats.noise_floor
    )
    return PairAnalysis(flow, stats, hist, ms, region)
