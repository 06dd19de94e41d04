"""What a pair owes to the pairs before it: expected direction, alerts, smoothing.

Directions are degrees in the run's reference (see :mod:`flowdir.motion`), times
seconds from the start of the source. :class:`Expectation` is ``center ±
tolerance``; :class:`AlertTracker` turns a direction series into alert
:class:`Event` s with hysteresis; :class:`Temporal` holds the smoother and one
tracker per scope (``"frame"`` or a region name), fed pair by pair by
:func:`~flowdir.video.track` or from stored rows by :func:`~flowdir.video.replay`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import circular, motion
from ..motion import FlowdirError
from .results import _num

#: The least moving area (px², source pixels) and speed (px/s) for a scope to count as
#: moving, unless the options say otherwise (``AnalysisOptions.min_area``/``min_speed``).
MIN_AREA = 100.0
MIN_SPEED = 0.0

__all__ = ["AlertTracker", "Event", "Expectation", "Temporal", "parse_expect"]


@dataclass(frozen=True)
class Expectation:
    """The expected direction ``center ± tolerance`` (degrees, in the run's reference).

    An alert starts once the dominant direction stays more than ``tolerance`` away
    for ``min_duration`` seconds, and ends once it stays within
    ``tolerance − hysteresis`` for ``min_duration`` seconds.
    """

    center: float
    tolerance: float
    min_duration: float = 0.5
    hysteresis: float = 5.0

    def __post_init__(self) -> None:
        if not (0 < self.tolerance < 180):
            raise FlowdirError(
                f"expect: tolerance must be between 0° and 180°; got {self.tolerance}"
            )
        if not (0 <= self.hysteresis < self.tolerance):
            raise FlowdirError("expect: hysteresis must be ≥ 0° and below the tolerance")
        if not (self.min_duration >= 0 and math.isfinite(self.min_duration)):
            raise FlowdirError("expect: min_duration must be ≥ 0 seconds")

    @classmethod
    def parse(cls, text: str, **kwargs: Any) -> Expectation:
        """``"90±30"`` or ``"90+-30"`` or ``"90,30"``: centre and tolerance in degrees."""
        m = re.fullmatch(r"\s*(-?\d+(?:\.\d*)?)\s*(?:±|\+-|\+/-|,)\s*(\d+(?:\.\d*)?)\s*", text)
        if not m:
            raise FlowdirError(
                f"expect {text!r}: write the direction and tolerance as 90±30 "
                "(or 90+-30), in degrees of the chosen reference"
            )
        return cls(float(m.group(1)), float(m.group(2)), **kwargs)


def parse_expect(
    texts: Sequence[str], *, min_duration: float = 0.5, hysteresis: float = 5.0
) -> Expectation | dict[str, Expectation] | None:
    """``["90±30"]`` → one :class:`Expectation` for every scope; ``["left:90±30", …]``
    → one per named scope (``frame`` is the whole frame); ``[]`` → None."""
    if not texts:
        return None
    out: dict[str, Expectation] = {}
    for text in texts:
        scope, _, spec = text.rpartition(":") if ":" in text else ("", "", text)
        e = Expectation.parse(spec, min_duration=min_duration, hysteresis=hysteresis)
        if not scope:
            if len(texts) > 1:
                raise FlowdirError(
                    "--expect: give either one expectation for everything or NAME:90±30 per region"
                )
            return e
        out[scope.strip()] = e
    return out


@dataclass
class Event:
    """One alert: motion went against the expected direction from ``start`` to ``end``."""

    scope: str
    start: float
    end: float | None
    direction_deg: float
    speed: float
    max_deviation_deg: float
    pairs: int
    track_id: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "scope": self.scope,
            "start": self.start,
            "end": self.end,
            "duration": None if self.end is None else self.end - self.start,
            "direction_deg": _num(self.direction_deg),
            "speed": _num(self.speed),
            "max_deviation_deg": _num(self.max_deviation_deg),
            "pairs": self.pairs,
            "track_id": self.track_id,
        }


class AlertTracker:
    """Hysteresis state machine over a direction series, one per scope.

    Feed it each pair's time, dominant direction (NaN = nothing moves, which
    counts as not deviating) and speed, in order; it says whether an alert is on
    and collects the finished :class:`Event` s.
    """

    def __init__(self, expect: Expectation, scope: str = "frame", reference: str = "right-ccw"):
        self.expect = expect
        self.scope = scope
        self.reference = reference
        self.active = False
        self.events: list[Event] = []
        self._since: float | None = None  # when the present candidate change began
        self._samples: list[tuple[float, float, float]] = []  # (t, direction, speed) of the run

    def update(self, t: float, direction: float, speed: float) -> bool:
        e = self.expect
        deviation = (
            abs(float(motion.angle_difference(direction, e.center)))
            if math.isfinite(direction)
            else 0.0
        )
        outside = deviation > e.tolerance
        back = deviation <= e.tolerance - e.hysteresis
        if not self.active:
            if outside:
                self._since = t if self._since is None else self._since
                self._samples.append((t, direction, speed))
                if t - self._since >= e.min_duration - 1e-9:
                    self.active = True
                    self._start = self._since
                    self._since = None
            else:
                self._since = None
                self._samples.clear()
        else:
            self._samples.append((t, direction, speed))
            if back:
                self._since = t if self._since is None else self._since
                if t - self._since >= e.min_duration - 1e-9:
                    self._close(self._since)
            else:
                self._since = None
        return self.active

    def close(self, end: float) -> None:
        """The series ended at ``end`` (s; a track's last time): an alert on is closed
        there, with every sample up to and including ``end``; a candidate is dropped."""
        if self.active:
            self._close(end, inclusive=True)
        self._since = None
        self._samples.clear()

    def _close(self, end: float | None, inclusive: bool = False) -> None:
        inside = [
            s for s in self._samples if end is None or s[0] < end or (inclusive and s[0] <= end)
        ]
        dirs = np.array([s[1] for s in inside])
        speeds = np.array([s[2] for s in inside])
        mean = circular.mean_angle(dirs, reference=self.reference)
        dev = motion.angle_difference(dirs[np.isfinite(dirs)], self.expect.center)
        self.events.append(
            Event(
                self.scope,
                self._start,
                end,
                mean.direction,
                float(np.median(speeds)) if speeds.size else math.nan,
                float(np.max(np.abs(dev))) if np.size(dev) else math.nan,
                len(inside),
            )
        )
        self.active = False
        self._since = None
        self._samples.clear()

    def finish(self) -> list[Event]:
        """Close an alert still on at the end of the stream (its end stays open: None)."""
        if self.active:
            self._close(None)
        return self.events


class _Smoother:
    """Causal circular moving mean over the last ``window`` pairs (0/1 = off)."""

    def __init__(self, window: int, reference: str) -> None:
        self.window = max(1, window)
        self.reference = reference
        self._hist: list[tuple[float, float]] = []

    def update(self, direction: float, weight: float) -> float:
        self._hist.append((direction, weight))
        del self._hist[: -self.window]
        d = np.array([h[0] for h in self._hist])
        w = np.array([h[1] for h in self._hist])
        return circular.mean_angle(d, weights=w, reference=self.reference).direction


class Temporal:
    """What a pair's row owes to the pairs before it: the smoothed direction and alerts.

    :func:`track` feeds it pair by pair; :func:`replay` feeds it stored rows, so rows
    computed in separate pieces (time chunks of one video) can be stitched and get
    exactly the values one pass over the whole video gives.
    """

    def __init__(
        self,
        expects: dict[str, Expectation],
        *,
        smooth: int = 5,
        reference: str = "right-ccw",
        compensate: bool = False,
        min_area: float = 0.0,
        min_speed: float = 0.0,
    ) -> None:
        self.smoother = _Smoother(smooth, reference)
        self.trackers = {s: AlertTracker(e, s, reference) for s, e in expects.items()}
        self.compensate = compensate
        self.min_area, self.min_speed = float(min_area), float(min_speed)
        self.reference = reference
        self._track_on: dict[int, Event] = {}
        self.track_events: list[Event] = []

    def update(self, t: float, values: dict[str, tuple[Any, ...]]) -> tuple[float, dict[str, bool]]:
        """``values[scope] = (direction, speed, moving_fraction, object_direction,
        object_speed[, moving_area])``; returns the smoothed frame direction and each
        scope's alert.

        A scope deviates only when it moves enough: its ``moving_area`` (px², a row
        column; when given) ≥ ``min_area`` and its speed ≥ ``min_speed``; a still
        scope (direction NaN) never deviates. Every input is a row column, so
        :func:`~flowdir.video.replay` gives what one pass gives.
        """
        d, spd, mov = values["frame"][:3]
        smoothed = self.smoother.update(d, spd * mov)
        alerts = {}
        for scope, tr in self.trackers.items():
            v = values[scope]
            d, spd, _, od, ospd = v[:5]
            if self.compensate and od is not None:
                d, spd = od, ospd  # judged relative to the scene, camera motion removed
            area = v[5] if len(v) > 5 and v[5] is not None else math.inf
            if area < self.min_area or not (spd is not None and spd >= self.min_speed):
                d = math.nan  # not enough motion to deviate
            alerts[scope] = tr.update(t, d, math.nan if spd is None else spd)
        return smoothed, alerts

    def update_tracks(self, t: float, tracks: Sequence[Any], *, scope: str = "frame") -> list[int]:
        """Per-object alerts: feed the live confirmed tracks (e.g.
        :meth:`flowdir.objects.tracks.Tracker.update`'s) at time ``t``; a track
        moving against ``scope``'s expectation for its ``min_duration`` (its
        :meth:`~flowdir.objects.tracks.Track.against`, same hysteresis) raises an
        :class:`Event` with ``track_id``, from ``t`` until it stops doing so or is
        no longer fed. Returns the ids alerting now."""
        tr = self.trackers.get(scope)
        if tr is None:
            return []
        e = tr.expect
        now = {}
        for k in tracks:
            if k.against(
                center=e.center,
                tolerance=e.tolerance,
                alert_after=e.min_duration,
                hysteresis=e.hysteresis,
            ):
                now[int(k.id)] = k
        for tid, k in now.items():
            ev = self._track_on.get(tid)
            d = float(getattr(k, "flow_direction", math.nan))
            sp = float(getattr(k, "speed", math.nan))
            if ev is None:
                dev = (
                    abs(float(motion.angle_difference(d, e.center)))
                    if math.isfinite(d)
                    else math.nan
                )
                self._track_on[tid] = Event(scope, t, None, d, sp, dev, 1, track_id=tid)
            else:
                ev.pairs += 1
                ev.direction_deg, ev.speed = d, sp
                if math.isfinite(d):
                    dev = abs(float(motion.angle_difference(d, e.center)))
                    ev.max_deviation_deg = (
                        dev
                        if not math.isfinite(ev.max_deviation_deg)
                        else max(ev.max_deviation_deg, dev)
                    )
        for tid in [i for i in self._track_on if i not in now]:
            ev = self._track_on.pop(tid)
            ev.end = t
            self.track_events.append(ev)
        return sorted(now)

    def events(self) -> list[Event]:
        evs = [e for tr in self.trackers.values() for e in tr.finish()]
        evs += self.track_events + list(self._track_on.values())  # open ones: end None
        return sorted(evs, key=lambda e: (e.start, e.scope, e.track_id or 0))


def _expectations(expect: Any, scopes: list[str]) -> dict[str, Expectation]:
    if expect is None:
        return {}
    if isinstance(expect, str):  # "90±45" is one expectation, "left:90±45" one for left
        expect = parse_expect([expect])
    if isinstance(expect, Expectation):
        return dict.fromkeys(scopes, expect)
    unknown = set(expect) - set(scopes)
    if unknown:
        raise FlowdirError(
            f"expect names unknown region(s): {', '.join(sorted(unknown))}; "
            f"known: {', '.join(scopes)}"
        )
    return dict(expect)


def replay(
    rows: Sequence[dict[str, Any]],
    *,
    expect: Expectation | dict[str, Expectation] | None = None,
    smooth: int = 5,
    reference: str = "right-ccw",
    compensate: bool = False,
    min_area: float | None = None,
    min_speed: float | None = None,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Recompute ``direction_smoothed_deg``, ``alert`` and the events from stored rows.

    ``rows`` are one video's rows in time order (as :meth:`PairResult.rows` gives
    them); the result is new rows and the events, as one :func:`analyze_video`
    pass would have given them with the same ``min_area`` (px²) and ``min_speed``
    (px/s) (None: the options' defaults): a scope deviates only where its row's
    ``moving_area`` and ``speed`` reach them.
    """
    out = [dict(r) for r in rows]
    scopes = list(dict.fromkeys(r["scope"] for r in out))
    temporal = Temporal(
        _expectations(expect, scopes),
        smooth=smooth,
        reference=reference,
        compensate=compensate,
        min_area=MIN_AREA if min_area is None else min_area,
        min_speed=MIN_SPEED if min_speed is None else min_speed,
    )

    def nan(v: Any) -> float:
        return math.nan if v is None else float(v)

    i = 0
    while i < len(out):
        j = i
        while j < len(out) and out[j]["pair"] == out[i]["pair"] and out[j]["t"] == out[i]["t"]:
            j += 1
        group = out[i:j]
        values = {
            r["scope"]: (
                nan(r["direction_deg"]),
                float(r["speed"]),
                float(r["moving_fraction"]),
                None
                if r.get("object_direction_deg") is None and r.get("object_speed") is None
                else nan(r["object_direction_deg"]),
                None if r.get("object_speed") is None else float(r["object_speed"]),
                None if r.get("moving_area") is None else float(r["moving_area"]),
            )
            for r in group
        }
        smoothed, alerts = temporal.update(float(group[0]["t"]), values)
        for r in group:
            if r["scope"] == "frame":
                r["direction_smoothed_deg"] = _num(smoothed)
            r["alert"] = bool(alerts.get(r["scope"], False))
        i = j
    return out, [e.to_dict() for e in temporal.events()]
