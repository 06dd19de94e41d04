"""What a video analysis gives back: per-pair results, their rows, the summary.

:class:`PairResult` is one pair of frames; :meth:`PairResult.rows` flattens it
into rows with the columns :data:`ROW_COLUMNS` (one row for the frame, one per
region; the schema is in docs/video.md), alerts become rows with
:data:`EVENT_COLUMNS`. :func:`summarize` gives the whole clip's direction summary,
:class:`VideoResult` is what :func:`~flowdir.video.analyze_video` returns.
Non-finite numbers become None in rows (JSON-ready).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import circular, motion
from ..field import FlowField, FlowStats

if TYPE_CHECKING:
    from .sources import Frame
    from .temporal import Event

__all__ = ["EVENT_COLUMNS", "ROW_COLUMNS", "PairResult", "VideoResult", "summarize"]


def _num(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


@dataclass
class PairResult:
    """Direction and speed for one pair of frames (and each region, if any).

    ``t`` is the time of the pair's first frame, ``dt`` the time to its second.
    ``stats`` holds the whole-frame statistics (with camera and object motion),
    ``regions`` the per-region ones by name; ``alerts`` the alert state by scope.
    """

    index: int
    t: float
    dt: float
    frame_index: int
    stats: FlowStats
    regions: dict[str, FlowStats]
    smoothed_direction: float
    alerts: dict[str, bool]
    flow: FlowField | None = field(default=None, repr=False)
    frames: tuple[Frame, Frame] | None = field(default=None, repr=False)

    def rows(self, *, m_per_px: float | None = None) -> list[dict[str, Any]]:
        """Flat rows: one for the frame, one per region (see docs/video.md for the schema)."""
        out = [_row(self, "frame", self.stats, m_per_px, self.smoothed_direction)]
        for name, s in self.regions.items():
            out.append(_row(self, name, s, m_per_px, math.nan))
        return out


ROW_COLUMNS = (
    "pair",
    "t",
    "dt",
    "frame",
    "scope",
    "reference",
    "direction_deg",
    "direction_smoothed_deg",
    "speed",
    "speed_p90",
    "speed_unit",
    "coherence",
    "moving_fraction",
    "valid_fraction",
    "noise_floor_px",
    "camera_dx",
    "camera_dy",
    "camera_direction_deg",
    "camera_speed",
    "camera_rotation_deg",
    "camera_scale",
    "object_direction_deg",
    "object_speed",
    "object_moving_fraction",
    "alert",
    "speed_m_s",
    "speed_km_h",
)


def _row(
    p: PairResult, scope: str, s: FlowStats, m_per_px: float | None, smoothed: float
) -> dict[str, Any]:
    cam, obj = s.camera, s.objects
    return {
        "pair": p.index,
        "t": p.t,
        "dt": p.dt,
        "frame": p.frame_index,
        "scope": scope,
        "reference": s.reference,
        "direction_deg": _num(s.dominant_direction),
        "direction_smoothed_deg": _num(smoothed),
        "speed": s.speed_median,
        "speed_p90": s.speed_p90,
        "speed_unit": s.speed_unit,
        "coherence": _num(s.coherence),
        "moving_fraction": s.moving_fraction,
        "valid_fraction": s.valid_fraction,
        "noise_floor_px": s.noise_floor,
        "camera_dx": None if cam is None else cam.dx,
        "camera_dy": None if cam is None else cam.dy,
        "camera_direction_deg": None if cam is None else _num(cam.direction),
        "camera_speed": None if cam is None else cam.speed,
        "camera_rotation_deg": None if cam is None else cam.rotation,
        "camera_scale": None if cam is None else cam.scale,
        "object_direction_deg": None if obj is None else _num(obj.dominant_direction),
        "object_speed": None if obj is None else obj.speed_median,
        "object_moving_fraction": None if obj is None else obj.moving_fraction,
        "alert": bool(p.alerts.get(scope, False)),
        "speed_m_s": None if m_per_px is None else s.speed_median * m_per_px,
        "speed_km_h": None if m_per_px is None else s.speed_median * m_per_px * 3.6,
    }


EVENT_COLUMNS = (
    "scope",
    "start",
    "end",
    "duration",
    "direction_deg",
    "speed",
    "max_deviation_deg",
    "pairs",
)


@dataclass
class VideoResult:
    """What :func:`analyze_video` returns.

    ``summary`` is JSON-ready (see :func:`summarize`); ``rows`` the per-pair rows
    (empty with ``keep_rows=False``); ``events`` the alerts as dicts; ``problem``
    the message of a mid-stream failure (results before it are kept).
    """

    summary: dict[str, Any]
    rows: list[dict[str, Any]]
    events: list[dict[str, Any]]
    problem: str | None = None


def summarize(
    t: Sequence[float],
    dt: Sequence[float],
    direction: Sequence[float],
    speed: Sequence[float],
    *,
    reference: str,
    speed_unit: str,
    events: Sequence[Event] = (),
) -> dict[str, Any]:
    """The whole clip's direction summary from its per-pair series.

    The dominant direction is the circular mean over time (each moving pair
    weighted by its dt); ``coherence`` is that mean's resultant length (1 = it
    always moved the same way); ``sectors`` the share of moving time per 8-point
    compass sector (N = up on screen).
    """
    t_ = np.asarray(t, float)
    dt_ = np.asarray(dt, float)
    d_ = np.asarray(direction, float)
    s_ = np.asarray(speed, float)
    moving = np.isfinite(d_)
    mean = circular.mean_angle(d_, weights=dt_, reference=reference)
    names = motion.compass(d_[moving], reference=reference)
    moving_time = float(dt_[moving].sum())
    sectors = {n: 0.0 for n in ("N", "NE", "E", "SE", "S", "SW", "W", "NW")}
    for n, w in zip(np.atleast_1d(names), dt_[moving], strict=True):
        sectors[str(n)] += float(w) / moving_time if moving_time > 0 else 0.0
    return {
        "pairs": int(t_.size),
        "duration_s": float(t_[-1] + dt_[-1] - t_[0]) if t_.size else 0.0,
        "dominant_direction_deg": _num(mean.direction),
        "compass": motion.compass(mean.direction, reference=reference) if t_.size else "",
        "coherence": _num(mean.coherence) if moving.any() else None,
        "speed": float(np.median(s_)) if s_.size else 0.0,
        "speed_p90": float(np.percentile(s_, 90)) if s_.size else 0.0,
        "speed_unit": speed_unit,
        "moving_share": float(moving_time / dt_.sum()) if dt_.size and dt_.sum() > 0 else 0.0,
        "sectors": sectors,
        "alerts": len(events),
        "reference": reference,
    }


def _series_rows(series: dict[str, list[float]], reference: str, unit: str) -> list[dict]:
    return [
        {
            "t": t,
            "direction_deg": _num(d),
            "direction_smoothed_deg": _num(sm),
            "speed": s,
            "scope": "frame",
            "reference": reference,
            "speed_unit": unit,
        }
        for t, d, s, sm in zip(series["t"], series["d"], series["s"], series["sm"], strict=True)
    ]
