"""Directional counting lines: tracks crossing a segment each way, and flux without objects.

A :class:`CountingLine` from (x1, y1) to (x2, y2) (source pixels, image axes, y
**down**) has two crossing headings, the directions of its two normals under the
chosen reference: heading 0 is the normal ``(y2 − y1, −(x2 − x1))`` in image axes,
heading 1 its opposite. A vertical line drawn downwards counts 0° and 180°
(right-ccw), a horizontal one drawn rightwards 90° (up the screen) and −90°.

:class:`LineCounter` counts tracks (:mod:`flowdir.objects.tracks`) whose centroid
path crosses the segment, each track at most once per heading; a crossing counts
once the track has stayed ``settle`` updates on the far side, so jitter back and
forth at the line counts nothing extra; a track starts on the side where it was first
seen (``history[0]``), so one confirmed at the line still counts. A crossing counts
only when it goes the way the track travels over its life (its displacement since
it was first seen and the mean of its flow velocities both point across the line
that way): a limb that swings back, or a centroid that jumps back when a box grows, counts nothing.
Tracks merged as fragments of one body (:meth:`LineCounter.alias`) count once, and
so do tracks that are one body where they cross: a track whose box, when its path
meets the segment or when its crossing would count, mostly covers or lies mostly
inside the box of another track matched in the same pair does not count a heading
that the other has counted (a walker's legs and body, a car's front and its whole,
each a track for a while).
:meth:`CountingLine.flux` measures, with no objects at all, the moving area that
crosses each way per second (px²/s): for crowds too dense to split.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import motion
from ..field import FlowField
from ..motion import FlowdirError

__all__ = ["CountingLine", "Crossing", "LineCounter"]

_NUM = r"\s*(-?\d+(?:\.\d*)?)\s*"


@dataclass(frozen=True)
class CountingLine:
    """A named segment (x1, y1) → (x2, y2), source pixels, y down.

    Examples
    --------
    >>> line = CountingLine.parse("L1=0,216,767,216")
    >>> line.name, line.headings()
    ('L1', (90.0, -90.0))
    >>> CountingLine("V", 100, 0, 100, 200).headings()
    (0.0, 180.0)
    """

    name: str
    x1: float
    y1: float
    x2: float
    y2: float

    def __post_init__(self) -> None:
        vals = (self.x1, self.y1, self.x2, self.y2)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
            raise FlowdirError(
                f"line {self.name!r}: coordinates must be finite numbers; got {vals}"
            )
        if self.x1 == self.x2 and self.y1 == self.y2:
            raise FlowdirError(f"line {self.name!r}: its two ends are the same point")

    @classmethod
    def parse(cls, text: str) -> CountingLine:
        """``"NAME=x1,y1,x2,y2"`` (source pixels, y down) → a line.

        Raises
        ------
        FlowdirError
            Naming the line and what is wrong with the text.
        """
        if not isinstance(text, str) or "=" not in text:
            raise FlowdirError(f"line {text!r}: write it as NAME=x1,y1,x2,y2 (pixels, y down)")
        name, _, spec = text.partition("=")
        name = name.strip()
        if not name:
            raise FlowdirError(f"line {text!r}: it has no name before '='; write NAME=x1,y1,x2,y2")
        m = re.fullmatch(",".join([_NUM] * 4), spec)
        if not m:
            raise FlowdirError(
                f"line {name!r}: {spec.strip()!r} is not four numbers x1,y1,x2,y2 (pixels, y down)"
            )
        return cls(name, *(float(g) for g in m.groups()))

    @property
    def normal(self) -> tuple[float, float]:
        """Unit normal of heading 0 in image axes (y down)."""
        ex, ey = self.x2 - self.x1, self.y2 - self.y1
        n = math.hypot(ex, ey)
        return ey / n, -ex / n

    @property
    def length(self) -> float:
        return math.hypot(self.x2 - self.x1, self.y2 - self.y1)

    def headings(self, *, reference: str = "right-ccw") -> tuple[float, float]:
        """The two crossing headings (degrees under ``reference``): normal 0, then its opposite."""
        nx, ny = self.normal
        a = float(motion.direction(nx, ny, reference=reference))
        b = float(motion.direction(-nx, -ny, reference=reference))
        return round(a, 9) + 0.0, round(b, 9) + 0.0

    def side(self, x: Any, y: Any) -> Any:
        """Signed distance (px) of points from the line's infinite extension.

        Positive on the side heading 0 points to.
        """
        nx, ny = self.normal
        return (np.asarray(x, float) - self.x1) * nx + (np.asarray(y, float) - self.y1) * ny

    def intersect(self, p: tuple[float, float], q: tuple[float, float]) -> float | None:
        """Where the step p → q crosses the segment: its fraction in [0, 1], or None."""
        rx, ry = q[0] - p[0], q[1] - p[1]
        sx, sy = self.x2 - self.x1, self.y2 - self.y1
        den = rx * sy - ry * sx
        if den == 0:
            return None
        wx, wy = self.x1 - p[0], self.y1 - p[1]
        t = (wx * sy - wy * sx) / den
        u = (wx * ry - wy * rx) / den
        return t if 0.0 <= t <= 1.0 and 0.0 <= u <= 1.0 else None

    def flux(
        self,
        flow: FlowField,
        *,
        mask: NDArray[np.bool_] | None = None,
        floor: float = 0.5,
    ) -> tuple[float, float]:
        """Moving area crossing the segment per second, each way (px²/s; px²/pair without dt).

        Integrates, along the segment (one sample per pixel of its length, nearest
        pixel), the flow component along each normal over moving pixels.

        Parameters
        ----------
        flow : FlowField
            Dense flow, px per pair, image axes (y down).
        mask : ndarray of bool, optional
            Moving pixels at the flow's resolution; without it ``|flow| > floor``.
        floor : float
            Displacement (px per pair) above which a pixel moves, when no mask is given.

        Returns
        -------
        (heading 0, heading 1) : float
            px²/s crossing towards each heading.

        Examples
        --------
        >>> f = FlowField(np.full((20, 20), 2.0), np.zeros((20, 20)), dt=0.5)
        >>> CountingLine("V", 10, 0, 10, 19).flux(f)   # 4 px/s right over a 19 px segment
        (76.0, 0.0)
        """
        h, w = flow.shape
        n = max(2, int(math.ceil(self.length)) + 1)
        t = (np.arange(n) + 0.5) / n
        xs = np.rint(self.x1 + t * (self.x2 - self.x1)).astype(int)
        ys = np.rint(self.y1 + t * (self.y2 - self.y1)).astype(int)
        inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
        xs, ys = xs[inside], ys[inside]
        ds = self.length / n
        dx, dy = flow.dx[ys, xs].astype(float), flow.dy[ys, xs].astype(float)
        m = (dx * dx + dy * dy > floor * floor) if mask is None else np.asarray(mask)[ys, xs]
        nx, ny = self.normal
        along = (dx * nx + dy * ny)[m] / (flow.dt if flow.dt is not None else 1.0)
        return float(along[along > 0].sum() * ds) + 0.0, float(-along[along < 0].sum() * ds) + 0.0


@dataclass(frozen=True)
class Crossing:
    """A track crossing a line: ``time`` (s) when its centroid path met the segment."""

    line: str
    track_id: int
    heading: int  # 0 or 1: which normal
    heading_deg: float
    time: float


def _travel(item: Any, pos: tuple[float, float]) -> tuple[tuple[float, float], ...]:
    """A track's life so far: its displacement since first seen and its mean flow
    velocity (image axes); nothing for a bare (id, position)."""
    hist = getattr(item, "history", None)
    if not hist:
        return ()
    h0 = hist[0]
    n = len(hist)
    flow = (sum(r["vx"] for r in hist) / n, sum(r["vy"] for r in hist) / n)
    return (pos[0] - h0["x"], pos[1] - h0["y"]), flow


def _goes(travel: tuple[tuple[float, float], ...], normal: tuple[float, float], s: float) -> bool:
    """Whether every vector of ``travel`` points to side ``s`` of a line with ``normal``."""
    return all((vx * normal[0] + vy * normal[1]) * s > 0 for vx, vy in travel)


@dataclass
class _Side:
    settled: float = 0.0  # −1, +1, or 0 before the track was first seen off the line
    pending: int = 0  # updates on the far side since the (first) intersection
    cross_time: float | None = None
    last: tuple[float, float] | None = None
    last_t: float = 0.0
    # root ids of the tracks one body with this one when its path met the segment
    bodies: frozenset[int] = frozenset()


def _one_box(a: Any, b: Any) -> bool:
    """Whether boxes ``a`` and ``b`` (x, y, w, h) are one body's: at least half of the
    smaller lies inside the larger."""
    iw = min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0])
    ih = min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return False
    return iw * ih >= 0.5 * min(a[2] * a[3], b[2] * b[3])


class LineCounter:
    """Counts tracks crossing lines, each way, and accumulates the object-free flux.

    Parameters
    ----------
    lines : list of CountingLine
    reference : str
        Reference of the reported headings.
    settle : int
        Updates (pairs) a track must stay on the far side before its crossing
        counts; 1 counts at once. Each track counts at most once per heading.
    margin : float
        A centroid within ``margin`` px of the line is on neither side.

    Examples
    --------
    >>> c = LineCounter([CountingLine("V", 50, 0, 50, 100)], settle=2)
    >>> for k, x in enumerate([40, 45, 52, 48, 53, 56, 60]):   # jitters across once
    ...     _ = c.update([(1, (x, 50.0))], t=k * 0.1)
    >>> c.summary()[0]["crossings"]
    [{'heading_deg': 0.0, 'count': 1}, {'heading_deg': 180.0, 'count': 0}]
    """

    def __init__(
        self,
        lines: list[CountingLine],
        *,
        reference: str = "right-ccw",
        settle: int = 2,
        margin: float = 1.0,
    ) -> None:
        names = [ln.name for ln in lines]
        if len(set(names)) != len(names):
            raise FlowdirError(f"line names must differ; got {names}")
        if not isinstance(settle, int) or settle < 1:
            raise FlowdirError(f"settle must be a whole number of pairs ≥ 1; got {settle!r}")
        self.lines = list(lines)
        self.reference = reference
        self.settle = settle
        self.margin = float(margin)
        self.crossings: list[Crossing] = []
        self.flux_area = {ln.name: [0.0, 0.0] for ln in self.lines}  # px² each way
        self._state: dict[tuple[str, int], _Side] = {}
        self._counted: dict[tuple[str, int], set[int]] = {}  # (line, root id) → headings
        self._root: dict[int, int] = {}  # merged track id → the id it was merged into
        self._headings = {ln.name: ln.headings(reference=reference) for ln in self.lines}

    def update(
        self, positions: Any, *, t: float, ready: Callable[[Any], bool] | None = None
    ) -> list[Crossing]:
        """Feed this pair's track positions; returns the crossings counted now.

        Parameters
        ----------
        positions : iterable of (track_id, (x, y)) or of Track
            Centroids, source pixels, y down (a :class:`~flowdir.objects.tracks.Track`
            gives its ``id`` and ``position``).
        t : float
            Time of the pair, seconds.
        ready : callable, optional
            ``ready(item)``: whether a track may count a crossing yet (e.g. it has
            travelled far enough); a crossing waits on the far side until it may.
        """
        new: list[Crossing] = []
        items = list(positions)
        boxes = [(item.id, item.box) for item in items if hasattr(item, "box")]
        for item in items:
            tid, pos = (item.id, item.position) if hasattr(item, "position") else item
            pos = (float(pos[0]), float(pos[1]))
            travel = _travel(item, pos)
            for ln in self.lines:
                st = self._state.get((ln.name, tid))
                if st is None:
                    st = self._state[(ln.name, tid)] = self._start(ln, item, t)
                d = float(ln.side(*pos))
                s = 0.0 if abs(d) <= self.margin else math.copysign(1.0, d)
                if st.last is not None and st.settled != 0.0:
                    frac = ln.intersect(st.last, pos)
                    if frac is not None and st.cross_time is None:
                        st.cross_time = st.last_t + frac * (t - st.last_t)
                        st.bodies = self._bodies(item, tid, boxes)
                if s != 0.0 and st.settled == 0.0:
                    st.settled = s
                elif s != 0.0 and s != st.settled:
                    if st.cross_time is None:  # went round the segment's end
                        st.settled, st.pending = s, 0
                    else:
                        st.pending += 1
                        heading = 0 if s > 0 else 1
                        counted = self._counted.setdefault((ln.name, self.root(tid)), set())
                        if (
                            st.pending >= self.settle
                            and heading not in counted
                            and not (_goes(travel, ln.normal, s) and (ready is None or ready(item)))
                        ):
                            pass  # on the far side, not (yet) going that way: wait
                        elif st.pending >= self.settle:
                            if heading not in counted and any(
                                heading in self._counted.get((ln.name, self.root(b)), ())
                                for b in st.bodies | self._bodies(item, tid, boxes)
                            ):
                                counted.add(heading)  # the body it is part of counted it
                            elif heading not in counted:
                                counted.add(heading)
                                c = Crossing(
                                    ln.name,
                                    tid,
                                    heading,
                                    self._headings[ln.name][heading],
                                    st.cross_time,
                                )
                                self.crossings.append(c)
                                new.append(c)
                            st.settled, st.pending, st.cross_time = s, 0, None
                            st.bodies = frozenset()
                elif s == st.settled:
                    st.pending, st.cross_time, st.bodies = 0, None, frozenset()
                st.last, st.last_t = pos, t
        return new

    def _start(self, ln: CountingLine, item: Any, t: float) -> _Side:
        """A track new to the counter starts on the side where it was *first seen*
        (``history[0]``), not where it is now: a track confirmed within ``margin`` of
        the line would otherwise settle on the far side and never count the crossing
        its history made."""
        st = _Side()
        hist = getattr(item, "history", None)
        if hist:
            h0 = hist[0]
            d = float(ln.side(h0["x"], h0["y"]))
            if abs(d) > self.margin:
                st.settled = math.copysign(1.0, d)
                st.last, st.last_t = (float(h0["x"]), float(h0["y"])), float(h0.get("t", t))
        return st

    def _bodies(self, item: Any, tid: int, boxes: list[tuple[int, Any]]) -> frozenset[int]:
        """Root ids of the other tracks of this pair whose box is one body with
        ``item``'s (:func:`_one_box`); none for an item without a box."""
        box = getattr(item, "box", None)
        if box is None:
            return frozenset()
        return frozenset(self.root(i) for i, b in boxes if i != tid and _one_box(box, b))

    def root(self, tid: int) -> int:
        """The track a (possibly merged) track id now belongs to."""
        while tid in self._root:
            tid = self._root[tid]
        return tid

    def alias(self, young: int, old: int) -> list[Crossing]:
        """Track ``young`` was merged into ``old`` (fragments of one body): from now on
        they count as one. A heading both already counted on a line keeps only the
        older crossing; one only ``young`` counted is kept as ``old``'s. Returns the
        crossings removed."""
        young, old = self.root(young), self.root(old)
        if young == old:
            return []
        self._root[young] = old
        removed: list[Crossing] = []
        kept: list[Crossing] = []
        for c in self.crossings:
            if c.track_id != young:
                kept.append(c)
                continue
            mine = self._counted.setdefault((c.line, old), set())
            if c.heading in mine:
                removed.append(c)
            else:
                mine.add(c.heading)
                kept.append(Crossing(c.line, old, c.heading, c.heading_deg, c.time))
        self.crossings = kept
        for ln in self.lines:
            self._counted.setdefault((ln.name, old), set()).update(
                self._counted.pop((ln.name, young), set())
            )
        return removed

    def add_flux(
        self, flow: FlowField, *, mask: NDArray[np.bool_] | None = None, floor: float = 0.5
    ) -> dict[str, tuple[float, float]]:
        """Add one pair's object-free flux (:meth:`CountingLine.flux` × dt) to the totals.

        Returns this pair's px²/s per line and heading.
        """
        dt = flow.dt if flow.dt is not None else 1.0
        out = {}
        for ln in self.lines:
            a, b = ln.flux(flow, mask=mask, floor=floor)
            self.flux_area[ln.name][0] += a * dt
            self.flux_area[ln.name][1] += b * dt
            out[ln.name] = (a, b)
        return out

    def add_flux_values(self, values: dict[str, tuple[float, float]], dt: float) -> None:
        """Add one pair's flux (px²/s per line and heading, from :meth:`CountingLine.flux`,
        computed elsewhere, e.g. in a worker thread) over ``dt`` seconds to the totals."""
        for name, (a, b) in values.items():
            self.flux_area[name][0] += a * dt
            self.flux_area[name][1] += b * dt

    def counts(self, name: str) -> tuple[int, int]:
        """Crossings of line ``name`` towards heading 0 and heading 1."""
        c = [x for x in self.crossings if x.line == name]
        return sum(x.heading == 0 for x in c), sum(x.heading == 1 for x in c)

    def summary(self) -> list[dict[str, Any]]:
        """Per line: ``{"name", "x1", "y1", "x2", "y2", "crossings": [{"heading_deg", "count"}, …],
        "flux_px2": [heading 0, heading 1]}``."""
        out = []
        for ln in self.lines:
            n0, n1 = self.counts(ln.name)
            h0, h1 = self._headings[ln.name]
            out.append(
                {
                    "name": ln.name,
                    "x1": ln.x1,
                    "y1": ln.y1,
                    "x2": ln.x2,
                    "y2": ln.y2,
                    "crossings": [
                        {"heading_deg": h0, "count": n0},
                        {"heading_deg": h1, "count": n1},
                    ],
                    "flux_px2": list(self.flux_area[ln.name]),
                }
            )
        return out

    def binned(self, bin_s: float, *, end: float | None = None) -> list[dict[str, Any]]:
        """Counts per time bin for export.

        Rows ``{"line", "start", "end", "heading_deg", "count"}``.

        Bins are ``[k·bin_s, (k+1)·bin_s)`` seconds from 0 up to ``end`` (default:
        the last crossing); every line and heading gets a row in every bin.
        """
        if not (bin_s > 0 and math.isfinite(bin_s)):
            raise FlowdirError(f"bin_s must be > 0 seconds; got {bin_s!r}")
        last = max((c.time for c in self.crossings), default=0.0) if end is None else end
        nbins = int(math.floor(last / bin_s)) + 1
        rows = []
        for k in range(nbins):
            lo, hi = k * bin_s, (k + 1) * bin_s
            for ln in self.lines:
                for h, deg in enumerate(self._headings[ln.name]):
                    n = sum(
                        1
                        for c in self.crossings
                        if c.line == ln.name and c.heading == h and lo <= c.time < hi
                    )
                    rows.append(
                        {"line": ln.name, "start": lo, "end": hi, "heading_deg": deg, "count": n}
                    )
        return rows
