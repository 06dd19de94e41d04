"""What a video analysis gives back: per-pair results, their rows, the summary.

:class:`PairResult` is one pair of frames; :meth:`PairResult.rows` flattens it
into rows with the columns :data:`ROW_COLUMNS` (one row for the frame, one per
region; the schema is in docs/video.md), alerts become rows with
:data:`EVENT_COLUMNS`. :func:`summarize` gives the whole clip's direction summary,
:class:`VideoResult` is what :func:`~flowdir.video.analyze_video` returns.
Non-finite numbers become None in rows (JSON-ready).
"""

from __future__ import annotations

import dataclasses
import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .. import circular, motion
from ..field import CameraMotion, FlowField, FlowStats

if TYPE_CHECKING:
    from .sources import Frame
    from .temporal import Event

__all__ = [
    "EVENT_COLUMNS",
    "ROW_COLUMNS",
    "PairResult",
    "VideoResult",
    "summarize",
    "summarize_rows",
]


def _camera_to_source(c: CameraMotion | None, k: float) -> CameraMotion | None:
    """A camera motion fitted on frames resized by 1/``k``, in source pixels: the
    linear part stays, translations and speeds × ``k`` (M_src = S⁻¹ M S)."""
    if c is None or k == 1:
        return c
    m = [list(row) for row in c.matrix]
    m[0][2] *= k
    m[1][2] *= k
    m[2][0] /= k
    m[2][1] /= k
    return dataclasses.replace(c, matrix=m, dx=c.dx * k, dy=c.dy * k, speed=c.speed * k)


def _stats_to_source(s: FlowStats, k: float) -> FlowStats:
    """Statistics of a flow in processed pixels as source pixels (``k`` = 1/scale)."""
    if k == 1:
        return s
    px = {
        f: getattr(s, f) * k
        for f in ("speed_median", "speed_mean", "speed_p10", "speed_p90", "mean_dx", "mean_dy")
    }
    px["noise_floor"] = s.noise_floor * k
    if hasattr(s, "moving_area"):  # px² of the analysed frame
        px["moving_area"] = s.moving_area * k * k
    return dataclasses.replace(
        s,
        **px,
        camera=_camera_to_source(s.camera, k),
        objects=None if s.objects is None else _stats_to_source(s.objects, k),
    )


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
    "moving_area",
    "direction_share",
    "direction2_deg",
    "direction2_share",
    "still",
    "camera_kind",
    "camera_ambiguous",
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
        "moving_area": s.moving_area,
        "direction_share": _num(s.direction_share),
        "direction2_deg": _num(s.direction2),
        "direction2_share": s.direction2_share,
        "still": not math.isfinite(s.dominant_direction),
        "camera_kind": None if cam is None else (cam.kind or None),
        "camera_ambiguous": None if cam is None else bool(cam.ambiguous),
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
    "track_id",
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
    """The whole clip's direction summary from its per-pair series (the keys of
    before issue 12; :func:`summarize_rows` gives the full summary from rows).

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
    moving_time = float(dt_[moving].sum())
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
        "sectors": _sectors(d_[moving], dt_[moving], reference),
        "alerts": len(events),
        "reference": reference,
    }


_SECTORS = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")


def _sectors(d: NDArray, w: NDArray, reference: str) -> dict[str, float]:
    out = dict.fromkeys(_SECTORS, 0.0)
    total = float(w.sum())
    if d.size and total > 0:
        for n, wi in zip(np.atleast_1d(motion.compass(d, reference=reference)), w, strict=True):
            out[str(n)] += float(wi) / total
    return out


def _weighted_quantile(x: NDArray, w: NDArray, q: float) -> float:
    """The q-quantile (0..1) of x under weights w (the smallest x whose cumulative
    weight reaches q of the total)."""
    if x.size == 0 or float(w.sum()) <= 0:
        return 0.0
    o = np.argsort(x)
    c = np.cumsum(w[o])
    return float(x[o][min(int(np.searchsorted(c, q * c[-1])), x.size - 1)])


#: The numeric columns the summary reads, and the value a missing one (None) stands for.
_SUMMARY_NUMBERS = {
    "t": math.nan,
    "dt": 0.0,
    "direction_deg": math.nan,
    "speed": 0.0,
    "coherence": math.nan,
    "moving_area": math.nan,
    "direction_share": 1.0,
    "direction2_deg": math.nan,
    "direction2_share": 0.0,
}
#: Its other columns, kept as they come (shared strings, bools, None).
_SUMMARY_OTHERS = ("speed_unit", "still", "camera_kind", "camera_ambiguous")


class SummaryColumns:
    """The columns :func:`summarize_rows` reads of one scope's rows, gathered row by row.

    A long clip's rows are not kept (``keep_rows=False``) but its summary needs them:
    kept as per-pair dicts they cost ≈1 kB a pair (15 000 pairs in 10 minutes at
    25 fps), as columns 8 bytes a value (numbers in ``array('d')``, the rest as list
    slots to shared objects). ``object_speeds`` gathers the object rows' speeds.
    """

    def __init__(self, scope: str = "frame") -> None:
        self.scope = scope
        self.numbers = {k: array("d") for k in _SUMMARY_NUMBERS}
        self.others: dict[str, list[Any]] = {k: [] for k in _SUMMARY_OTHERS}
        self.has_still = False
        self.object_speeds = array("d")

    def __len__(self) -> int:
        return len(self.numbers["t"])

    def append(self, row: dict[str, Any]) -> None:
        """Add one row (a row of another scope is left out)."""
        if row.get("scope", "frame") != self.scope:
            return
        for k, col in self.numbers.items():
            v = row.get(k)
            col.append(_SUMMARY_NUMBERS[k] if v is None else float(v))
        for k, lst in self.others.items():
            lst.append(row.get(k))
        self.has_still = self.has_still or "still" in row

    def add_objects(self, rows: Sequence[dict[str, Any]]) -> None:
        """Add the speeds of object rows (those without one are left out)."""
        self.object_speeds.extend(float(r["speed"]) for r in rows if r.get("speed") is not None)

    def column(self, key: str) -> NDArray:
        """A numeric column as float64 (missing values as :data:`_SUMMARY_NUMBERS` says)."""
        return np.array(self.numbers[key], dtype=float)


def summarize_rows(
    rows: Sequence[dict[str, Any]] | SummaryColumns,
    *,
    reference: str,
    speed_unit: str | None = None,
    events: Sequence[Any] = (),
    objects: Sequence[Any] | None = None,
    scope: str = "frame",
) -> dict[str, Any]:
    """The clip's summary from its rows (:data:`ROW_COLUMNS`; one scope), as a batch
    that stitched chunks' rows can recompute it.

    A pair *moves* when its ``direction_deg`` is defined (not ``still``). Moving pairs
    are weighted by ``moving_area`` × ``dt`` (``dt`` alone for rows without
    ``moving_area``), so a car that passed outweighs the empty stretches around it
    and a big motion outweighs a small one.

    Keys: ``pairs``, ``duration_s``, ``still_s``, ``moving_s``, ``moving_share`` (of
    the time); ``dominant_direction_deg`` and ``compass`` (the main direction mode of
    the rows' two modes, weighted by area × share × dt), ``modes`` (list of
    ``{direction_deg, share}``, empty when unimodal) and ``streams`` (text:
    "two streams: 92° 48 %, −88° 45 %" or "one stream: 90°"); ``speed`` and
    ``speed_p90`` (weighted over moving pairs), ``object_speed`` (median over
    ``objects`` rows, when given); ``coherence`` (weighted mean of the pairs'
    spatial coherence), ``steadiness`` (resultant length of the pairs' directions
    over time: 1 = always the same way); ``sectors`` (weight share per compass
    sector); ``camera`` (``moving_share``: share of the time the camera moved,
    ``kinds``: share of the time per kind, ``ambiguous_share``: share of moving
    pairs whose camera split was ambiguous); ``warnings``; ``alerts``;
    ``reference``, ``speed_unit``.

    ``rows`` may be a :class:`SummaryColumns` already gathered (its own
    ``object_speeds`` are then read, ``objects`` only says whether objects were on).
    """
    if isinstance(rows, SummaryColumns):
        cols = rows
    else:
        cols = SummaryColumns(scope)
        for r in rows:
            cols.append(r)
        if objects is not None:
            cols.add_objects(objects)
    n = len(cols)
    _get = cols.column
    unit = speed_unit or (str(cols.others["speed_unit"][0]) if n else "px/s")
    t_, dt_ = _get("t"), _get("dt")
    d1 = _get("direction_deg")
    moving = np.isfinite(d1)
    if n and cols.has_still:
        moving &= ~np.array([bool(v) for v in cols.others["still"]])
    area = _get("moving_area")
    area = np.where(np.isfinite(area) & (area > 0), area, 1.0) if n else area
    w = np.where(moving, area * dt_, 0.0)
    share1 = _get("direction_share")
    share1 = np.where(np.isfinite(share1), share1, 1.0)
    d2, share2 = _get("direction2_deg"), _get("direction2_share")
    share2 = np.where(np.isfinite(d2) & np.isfinite(share2), share2, 0.0)
    ang = np.r_[d1[moving], d2[moving]]
    wm = np.r_[(w * share1)[moving], (w * share2)[moving]]
    ms = circular.modes(ang, weights=wm, reference=reference)
    mean = circular.mean_angle(d1, weights=w, reference=reference)
    main = ms[0].direction if ms else mean.direction
    multi = len(ms) >= 2
    coh = _get("coherence")
    okc = moving & np.isfinite(coh)
    spd = _get("speed")
    still_s = float(dt_[~moving].sum()) if n else 0.0
    moving_s = float(dt_[moving].sum()) if n else 0.0
    total = still_s + moving_s
    kinds_t: dict[str, float] = {}
    amb = 0.0
    amb_kinds: dict[str, float] = {}  # what the ambiguous pairs were read as
    kinds, ambiguous = cols.others["camera_kind"], cols.others["camera_ambiguous"]
    for k, a, dti, mv in zip(kinds, ambiguous, dt_, moving, strict=True):
        if k:
            kinds_t[str(k)] = kinds_t.get(str(k), 0.0) + float(dti)
        if mv and a:
            amb += float(dti)
            amb_kinds[str(k)] = amb_kinds.get(str(k), 0.0) + float(dti)
    cam_moving = sum(v for k, v in kinds_t.items() if k != "still")
    camera = {
        "moving_share": cam_moving / total if total > 0 and kinds_t else None,
        "kinds": {k: v / total for k, v in sorted(kinds_t.items())} if total > 0 else {},
        "ambiguous_share": amb / moving_s if moving_s > 0 and kinds_t else None,
    }
    warnings = []
    if camera["ambiguous_share"] and camera["ambiguous_share"] >= 0.1:
        # say what was chosen there: a fixed camera whose background a large mover hid
        # reads differently from an unclear pan
        read = max(amb_kinds, key=amb_kinds.__getitem__) if amb_kinds else None
        why = (
            "read as a still camera there, as little background was visible (a large mover?)"
            if read == "still"
            else f"read as {read} there"
            if read
            else "the camera's motion was unclear there"
        )
        warnings.append(
            f"camera split ambiguous in {100 * camera['ambiguous_share']:.0f} % of the moving "
            f"time: {why}"
        )
    if n and moving_s == 0:
        warnings.append("nothing moved: no direction or speed")
    elif multi:
        warnings.append("motion in several directions: the dominant direction is the main stream's")
    out: dict[str, Any] = {
        "pairs": n,
        "duration_s": float(t_[-1] + dt_[-1] - t_[0]) if n else 0.0,
        "still_s": still_s,
        "moving_s": moving_s,
        "moving_share": moving_s / total if total > 0 else 0.0,
        "dominant_direction_deg": _num(main),
        "compass": motion.compass(main, reference=reference) if moving.any() else "",
        "modes": [{"direction_deg": _num(m.direction), "share": m.share} for m in ms]
        if multi
        else [],
        "streams": _streams(ms),
        "coherence": float(np.average(coh[okc], weights=w[okc]))
        if okc.any() and w[okc].sum() > 0
        else None,
        "steadiness": _num(mean.coherence) if moving.any() else None,
        "speed": _weighted_quantile(spd[moving], w[moving], 0.5),
        "speed_p90": _weighted_quantile(spd[moving], w[moving], 0.9),
        "speed_unit": unit,
        "sectors": _sectors(d1[moving], w[moving], reference),
        "camera": camera,
        "warnings": warnings,
        "alerts": len(events),
        "reference": reference,
    }
    if objects:
        osp = np.array(cols.object_speeds, dtype=float)
        out["object_speed"] = float(np.median(osp)) if osp.size else None
    return out


def _streams(ms: Sequence[circular.Mode]) -> str:
    if not ms:
        return "no motion"
    words = {1: "one stream", 2: "two streams", 3: "three streams"}
    head = words.get(len(ms), f"{len(ms)} streams")
    parts = ", ".join(f"{m.direction:.0f}° {100 * m.share:.0f}%".replace("-", "−") for m in ms)
    return f"{head}: {parts}"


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
