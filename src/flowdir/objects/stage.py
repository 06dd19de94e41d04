"""Objects in a video's pipeline: one pair's detections in, tracks, crossings and rows out.

:class:`ObjectStage` is the sequential part of the objects work of
:func:`flowdir.video.track` (the segmentation runs in its worker threads): it feeds
each pair's objects to a :class:`~flowdir.objects.tracks.Tracker` and the tracks to a
:class:`~flowdir.objects.lines.LineCounter` in pair order, adds the object-free flux
of each line, and gives the object rows (:data:`OBJECT_COLUMNS`), the line counts
per time bin (:data:`COUNT_COLUMNS`) and the summary's ``lines``, ``flux`` and
``tracks``.

Everything here is in the **source's** pixels (x right, y down) and px/s, whatever
scale the frames were processed at: :func:`to_source` converts a detection made on
resized frames.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from .lines import CountingLine, Crossing, LineCounter
from .segment import MovingObject
from .tracks import Track, Tracker

__all__ = ["COUNT_COLUMNS", "OBJECT_COLUMNS", "ObjectStage", "to_source", "travelled"]

#: One row per confirmed track's detection per pair (``--objects FILE``). ``frame`` is
#: the 0-based index of the pair's first frame; x, y, w, h the box (top-left, size),
#: cx, cy the centroid, area px², all in source pixels, of this pair's detection.
#: ``vx``, ``vy`` (px/s, y down), ``speed`` (px/s), ``direction_deg`` (the reference)
#: and their 1σ standard errors ``speed_sigma``, ``direction_sigma_deg`` are the
#: object's velocity *now*: its track's flow velocities averaged over its newest pairs
#: that together moved 16 px, at most :data:`~flowdir.objects.tracks.RECENT_S` s
#: (0.3 s) back, outlier pairs and the older pairs of a turn or an acceleration left
#: out (:meth:`Track.recent_velocity`), which averages out the encoder's per-frame
#: jitter of the object's position;
#: ``pairs_averaged`` says over how many pairs. ``pair_speed`` (px/s) and
#: ``pair_direction_deg`` are this pair's own flow velocity, instantaneous and noisier.
#: ``crossed`` the lines this track's crossing was counted on at this pair (";"-joined).
OBJECT_COLUMNS = (
    "t", "frame", "pair", "id", "x", "y", "w", "h", "cx", "cy", "area", "vx", "vy",
    "direction_deg", "direction_sigma_deg", "speed", "speed_sigma", "speed_unit",
    "pairs_averaged", "pair_direction_deg", "pair_speed", "reference", "crossed",
)  # fmt: skip

#: One row per line, heading and time bin (``--counts FILE``): crossings counted in
#: [t0, t1) s and ``flux``, the moving area that crossed that way, px²/s (mean over
#: the bin's analysed time).
COUNT_COLUMNS = ("line", "heading_deg", "t0", "t1", "count", "flux")


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def to_source(obj: MovingObject, k: float) -> MovingObject:
    """``obj`` found on frames resized by 1/``k`` in source pixels (``k`` source px per
    processed px): box, centroid, area, velocities and their spreads."""
    if k == 1:
        return obj
    x, y, w, h = obj.box
    return dataclasses.replace(
        obj,
        box=(round(x * k), round(y * k), round(w * k), round(h * k)),
        area=obj.area * k * k,
        centroid=(obj.centroid[0] * k, obj.centroid[1] * k),
        vx=obj.vx * k,
        vy=obj.vy * k,
        speed=obj.speed * k,
        speed_std=obj.speed_std * k,
        speed_se=obj.speed_se * k,
    )


def travelled(track: Track, *, share: float = 0.5, least: float = 8.0) -> bool:
    """Whether a track has moved far enough to count a crossing: its centroid at
    least ``share`` of its box's shorter side (and ``least`` px) from where it was
    first seen. A fragment that flickers in place, or the changing box of
    something that does not go anywhere, crosses nothing."""
    h0 = track.history[0]
    x, y = track.position
    _, _, w, h = track.box
    return math.hypot(x - h0["x"], y - h0["y"]) >= max(least, share * min(w, h))


class ObjectStage:
    """Tracks, line counts and flux of one video, fed pair by pair in order.

    Parameters
    ----------
    lines : sequence of CountingLine
        Source pixels.
    reference : str
        Direction reference of rows, headings and tracks.
    count_bin : float
        Seconds per bin of :meth:`count_rows`.
    tracking : bool
        False: no tracks (``--no-objects``); lines then only measure the flux.
    """

    def __init__(
        self,
        lines: Sequence[CountingLine],
        *,
        reference: str = "right-ccw",
        count_bin: float = 60.0,
        tracking: bool = True,
    ) -> None:
        self.reference = reference
        self.count_bin = float(count_bin)
        self.tracking = tracking
        self.tracker = Tracker(reference=reference)
        self.counter = LineCounter(list(lines), reference=reference)
        self.rows_written = 0
        self._bins: dict[tuple[str, int, int], float] = {}  # (line, heading, bin) → px²
        self._time: dict[int, float] = {}  # bin → analysed seconds in it
        self._end = 0.0
        self._merged = 0  # tracker merges passed on to the counter

    def update(
        self,
        objects: Sequence[MovingObject],
        *,
        t: float,
        dt: float,
        flux: dict[str, tuple[float, float]] | None = None,
    ) -> tuple[list[Track], list[Crossing]]:
        """One pair at ``t`` (s) lasting ``dt``: its objects (source pixels; none for a
        still pair) and each line's flux (px²/s each way). Returns the confirmed tracks
        matched now and the crossings counted now."""
        live = self.tracker.update(objects, t=t) if self.tracking else []
        while self._merged < len(self.tracker.merges):  # fragments of one body count once
            self.counter.alias(*self.tracker.merges[self._merged])
            self._merged += 1
        crossings = self.counter.update(live, t=t, ready=travelled) if self.counter.lines else []
        b = int(math.floor(t / self.count_bin))
        self._time[b] = self._time.get(b, 0.0) + dt
        self._end = max(self._end, t + dt)
        if flux:
            self.counter.add_flux_values(flux, dt)
            for name, values in flux.items():
                for h, v in enumerate(values):
                    key = (name, h, b)
                    self._bins[key] = self._bins.get(key, 0.0) + v * dt
        return live, crossings

    def rows(
        self,
        live: Sequence[Track],
        crossings: Sequence[Crossing],
        *,
        t: float,
        pair: int,
        frame: int,
        speed_unit: str = "px/s",
    ) -> list[dict[str, Any]]:
        """The object rows (:data:`OBJECT_COLUMNS`) of one pair's matched tracks."""
        crossed: dict[int, list[str]] = {}
        for c in crossings:
            crossed.setdefault(c.track_id, []).append(c.line)
        out = []
        for tr in live:
            o = tr.last
            v = tr.recent_velocity()
            x, y, w, h = o.box
            out.append(
                {
                    "t": t,
                    "frame": frame,
                    "pair": pair,
                    "id": tr.id,
                    "x": x,
                    "y": y,
                    "w": w,
                    "h": h,
                    "cx": o.centroid[0],
                    "cy": o.centroid[1],
                    "area": o.area,
                    "vx": v.vx,
                    "vy": v.vy,
                    "direction_deg": _num(v.direction),
                    "direction_sigma_deg": _num(v.direction_sigma),
                    "speed": v.speed,
                    "speed_sigma": _num(v.speed_sigma),
                    "speed_unit": speed_unit,
                    "pairs_averaged": v.pairs,
                    "pair_direction_deg": _num(o.direction),
                    "pair_speed": o.speed,
                    "reference": self.reference,
                    "crossed": ";".join(dict.fromkeys(crossed.get(tr.id, []))),
                }
            )
        self.rows_written += len(out)
        return out

    def lines_summary(self) -> list[dict[str, Any]]:
        """Per line ``{"name", "x1", "y1", "x2", "y2", "crossings": [{"heading_deg",
        "count"}, {"heading_deg", "count"}]}`` (heading 0, then its opposite)."""
        return [{k: v for k, v in d.items() if k != "flux_px2"} for d in self.counter.summary()]

    def flux_summary(self) -> list[dict[str, Any]]:
        """Per line and heading: the moving area that crossed, px² in all and px²/s
        over the analysed time."""
        span = sum(self._time.values())
        out = []
        for d in self.counter.summary():
            out.append(
                {
                    "name": d["name"],
                    "headings": [
                        {
                            "heading_deg": c["heading_deg"],
                            "px2": a,
                            "px2_per_s": a / span if span > 0 else 0.0,
                        }
                        for c, a in zip(d["crossings"], d["flux_px2"], strict=True)
                    ],
                }
            )
        return out

    def tracks_summary(self) -> list[dict[str, Any]]:
        """Every confirmed track: id, first and last time (s), matched pairs, direction
        from its flow (area-weighted circular mean) and from its trajectory, median
        speed (px/s)."""
        out = []
        for tr in self.tracker.tracks:
            out.append(
                {
                    "id": tr.id,
                    "t_start": tr.first_t,
                    "t_end": tr.last_t,
                    "pairs": tr.hits,
                    "direction_deg": _num(tr.flow_direction),
                    "trajectory_direction_deg": _num(tr.trajectory_direction),
                    "speed": _num(tr.speed),
                    "merged_ids": list(tr.merged_ids),
                }
            )
        return out

    def count_rows(self) -> list[dict[str, Any]]:
        """Line counts per time bin (:data:`COUNT_COLUMNS`), every line and heading in
        every bin from 0 to the end of the analysed time."""
        if not self.counter.lines:
            return []
        bins = self.counter.binned(self.count_bin, end=max(self._end - 1e-9, 0.0))
        out = []
        for r in bins:
            k = int(round(r["start"] / self.count_bin))
            line = next(ln for ln in self.counter.lines if ln.name == r["line"])
            h = 0 if r["heading_deg"] == line.headings(reference=self.reference)[0] else 1
            span = self._time.get(k, 0.0)
            area = self._bins.get((r["line"], h, k), 0.0)
            out.append(
                {
                    "line": r["line"],
                    "heading_deg": r["heading_deg"],
                    "t0": r["start"],
                    "t1": r["end"],
                    "count": r["count"],
                    "flux": area / span if span > 0 else 0.0,
                }
            )
        return out

    def finish(self) -> None:
        """End every live track (the summary's tracks include them)."""
        self.tracker.finish()
