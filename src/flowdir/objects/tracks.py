"""Tracks of moving objects: Kalman filter per object, Hungarian assignment per pair.

Each track is a constant-velocity :class:`cv2.KalmanFilter` on the centroid and the
box size, state ``(x, y, w, h, vx, vy, vw, vh)`` in source pixels and px/s (image
axes, y **down**). Unlike a detection-only tracker, each detection's own flow
velocity is a *measurement* (``(x, y, w, h, vx, vy)``), so a track's velocity is
right from its first pair and its predicted position ``centroid + v·dt`` is where
the object really goes — two objects passing each other stay apart.

Assignment is the least-cost matching (:func:`match`: Hungarian where tracks
compete) on a cost mixing ``1 − IoU`` of the predicted and detected boxes, the
centroid distance to the prediction and the velocity difference, both over a gate
of ``max(gate_px, 0.75 · box size)``; pairs beyond the gate, or moving opposite
ways, never match,
and a match must cost less than leaving the track and the detection unmatched
(1: no overlap at the gate's edge), so a track coasts for a pair rather than give
its body's detection to a fragment's track and take a speck at its edge.

Life: a track is born tentative, is confirmed (and only then gets its id, 1, 2, …)
after ``min_hits`` matched pairs in a row, and ends after ``max_misses``
consecutive pairs without a match (counted in pairs: at 25 fps the default 5 is
0.2 s). A tentative track that misses once is dropped.

Fragments: a big low-texture body (a car seen from above) can break into pieces
that each look like an object — its front and rear halves, a windscreen. Two tracks
are *one body* (:func:`one_body`) when they move alike (velocities within 15 % of
the faster) and their boxes overlap, or lie one behind the other along the motion
with a gap under half the longer box, side by side across it. A tentative track
that is one body with a confirmed track is absorbed into it (the confirmed track's
box grows to cover both) and never confirmed on its own; a confirmed track that
stays one body with an older confirmed track for ``merge_after`` pairs in a row is
merged into it (:attr:`Tracker.merges` records ``(younger id, older id)``; the
younger leaves :attr:`Tracker.tracks`, the older lists it in ``merged_ids``).
"""

from __future__ import annotations

import functools
import math
from collections import deque
from collections.abc import Iterable
from typing import Any, NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from .. import circular, motion
from ..motion import FlowdirError
from .segment import _ADD, MovingObject, _median, _std, agree, merge

__all__ = ["RECENT_S", "Recent", "Track", "Tracker", "match", "one_body"]

_BIG = 1e6
#: Seconds of a track's recent pairs averaged into its velocity (:meth:`Track.recent_velocity`)
RECENT_S = 0.3


class Recent(NamedTuple):
    """A track's recent velocity (:meth:`Track.recent_velocity`)."""

    vx: float
    vy: float
    speed: float
    direction: float
    speed_sigma: float
    direction_sigma: float
    pairs: int


#: The cost of a match no better than none: a detection at the gate's edge that does
#: not overlap the track's box costs 1. Leaving a track and a detection unmatched costs
#: this together (half each), so the assignment never pairs a track with a poor
#: detection just to match more pairs.
_NO_MATCH = 1.0


class Track:
    """One object followed over pairs.

    Attributes
    ----------
    id : int
        1, 2, … in order of confirmation; 0 while tentative.
    hits, misses : int
        Matched pairs so far; consecutive pairs without a match now.
    first_t, last_t : float
        Times (s) of the first and the latest matched pair.
    history : list of dict
        Per matched pair: ``t`` (s), ``x``, ``y`` (measured centroid, px, y down),
        ``w``, ``h`` (px), ``vx``, ``vy`` (flow velocity, px/s), ``direction``
        (deg, reference), ``speed`` (px/s), ``area`` (px²).
    trail : deque of (x, y)
        The last ``trail`` filtered centroids, px, for drawing.
    last : MovingObject
        The latest matched detection (its box, area, velocity and spreads).

    Whether a track moves against an expected direction is judged by the video
    pipeline (:mod:`flowdir.video.temporal`'s alert state machine, one per track):
    objects know nothing of expectations, so that video may import objects.
    """

    def __init__(self, obj: MovingObject, t: float, trail: int, reference: str) -> None:
        self.id = 0
        self.merged_ids: list[int] = []
        self.last = obj
        self.hits = 1
        self.misses = 0
        self.first_t = self.last_t = t
        self.reference = reference
        self.history: list[dict[str, float]] = []
        self.trail: deque[tuple[float, float]] = deque(maxlen=trail)
        kf = cv2.KalmanFilter(8, 6)
        kf.measurementMatrix = np.eye(6, 8, dtype=np.float32)
        kf.errorCovPost = np.diag([4, 4, 16, 16, 100, 100, 400, 400]).astype(np.float32)
        x, y = obj.centroid
        w, h = obj.box[2], obj.box[3]
        kf.statePost = np.array([[x], [y], [w], [h], [obj.vx], [obj.vy], [0], [0]], np.float32)
        self.kf = kf
        self._record(obj, t)

    # --- filter -------------------------------------------------------------

    def predict(self, dt: float) -> None:
        """Advance the filter by ``dt`` seconds (constant velocity)."""
        self.kf.transitionMatrix, self.kf.processNoiseCov = _predict_mats(dt)
        self.kf.predict()
        # OpenCV's predict leaves statePost stale: coasting tracks must move on.
        self.kf.statePost = self.kf.statePre.copy()
        self.kf.errorCovPost = self.kf.errorCovPre.copy()

    def correct(self, obj: MovingObject, t: float, dt: float) -> None:
        """Fold in this pair's detection."""
        self.kf.measurementNoiseCov = _measurement_noise(dt)
        z = np.array(
            [[obj.centroid[0]], [obj.centroid[1]], [obj.box[2]], [obj.box[3]], [obj.vx], [obj.vy]],
            np.float32,
        )
        self.kf.correct(z)
        self.hits += 1
        self.misses = 0
        self.last_t = t
        self._record(obj, t)

    def _record(self, obj: MovingObject, t: float) -> None:
        self.last = obj
        self.history.append(
            {
                "t": t,
                "x": obj.centroid[0],
                "y": obj.centroid[1],
                "w": float(obj.box[2]),
                "h": float(obj.box[3]),
                "vx": obj.vx,
                "vy": obj.vy,
                "direction": obj.direction,
                "speed": obj.speed,
                "area": obj.area,
            }
        )
        self.trail.append(self.position)

    # --- state --------------------------------------------------------------

    @property
    def position(self) -> tuple[float, float]:
        """Filtered centroid (x, y), px, y down."""
        s = self.kf.statePost
        return float(s[0, 0]), float(s[1, 0])

    @property
    def box(self) -> tuple[float, float, float, float]:
        """Filtered box (x, y, w, h): top-left corner and size, px, y down."""
        s = self.kf.statePost[:, 0]
        w, h = max(float(s[2]), 1.0), max(float(s[3]), 1.0)
        return float(s[0]) - w / 2, float(s[1]) - h / 2, w, h

    @property
    def velocity(self) -> tuple[float, float]:
        """Filtered velocity (vx, vy), px/s, image axes (vy > 0 = down)."""
        s = self.kf.statePost
        return float(s[4, 0]), float(s[5, 0])

    @property
    def age(self) -> float:
        """Seconds from the first to the latest matched pair."""
        return self.last_t - self.first_t

    @property
    def confirmed(self) -> bool:
        return self.id > 0

    @property
    def flow_direction(self) -> float:
        """Circular mean of the per-pair flow directions weighted by area (deg, reference)."""
        d = np.array([r["direction"] for r in self.history])
        w = np.array([r["area"] for r in self.history])
        return float(circular.mean_angle(d, weights=w, reference=self.reference).direction)

    @property
    def speed(self) -> float:
        """Median of the per-pair flow speeds, px/s."""
        return float(np.median([r["speed"] for r in self.history]))

    def recent_velocity(
        self,
        window: float = RECENT_S,
        *,
        travel: float = 16.0,
        tol: float = 0.1,
        floor_px: float = 0.25,
    ) -> Recent:
        """The object's velocity now: the mean of its per-pair flow velocities over the
        last ``window`` seconds, robust to outliers and to turns.

        One pair's flow velocity carries the encoder's jitter of the object's position
        (0.2–0.3 px per frame at CRF 35: 5 % of a 1.5 px/frame object); summed over n
        pairs the displacements telescope, so the mean's error is the jitter over the
        distance travelled: the newest pairs that together moved ``travel`` px (16:
        under 3 % for 0.3 px of jitter) are averaged, at most ``window`` s of them, so
        a fast object (a walker at 10 fps: 2 pairs) lags less than a slow one. Pairs
        whose velocity differs from the newest pairs' (the component-wise median of
        the last three) by more than ``tol`` of its speed plus ``floor_px`` px per
        pair, or by more than three times the pairs' noise (estimated from successive
        differences) where that is larger, are left out: an outlier pair, and the
        older pairs of a turn or an acceleration, so that the mean follows a real
        change within a few pairs instead of lagging half the window.

        Parameters
        ----------
        window : float
            Seconds back from the latest matched pair (0.3: 8 pairs at 25 fps).
        travel : float
            Distance (px) the averaged pairs together move, when reached sooner.
        tol : float
            Relative velocity difference (share of the speed) a pair may have.
        floor_px : float
            Absolute difference allowed on top, px per pair (the flow's noise).

        Returns
        -------
        Recent
            ``vx``, ``vy`` (px/s, image axes, y down), ``speed`` (px/s),
            ``direction`` (deg, the track's reference), their 1σ standard errors
            ``speed_sigma`` (px/s) and ``direction_sigma`` (deg) from the kept
            pairs' scatter (with one pair: the detection's own), and ``pairs`` kept.
        """
        hist = self.history
        since = hist[-1]["t"] - window - 1e-9
        i = len(hist)  # the history is in time order: the pairs since are its tail
        while i > 0 and hist[i - 1]["t"] >= since:
            i -= 1
        h = hist[i:]
        v = np.array([[r["vx"], r["vy"]] for r in h], float)
        t = np.array([r["t"] for r in h], float)
        dt = _median(np.diff(t)) if len(t) > 1 else 0.0
        if dt > 0:  # the newest pairs that moved ``travel`` px are enough: fewer pairs lag less
            moved = np.cumsum(np.hypot(*v[::-1].T) * dt)
            n = int(np.searchsorted(moved, travel)) + 1
            v, t = v[-n:], t[-n:]
        ref = np.array([_median(v[-3:, 0]), _median(v[-3:, 1])])
        lim = tol * math.hypot(*ref) + (floor_px / dt if dt > 0 else 0.0)
        if len(v) >= 3:  # never tighter than 3σ of the pairs' own noise, from successive
            # differences (a turn or an acceleration barely changes one pair to the next);
            # the median |Δv| of 2-D noise of σ per axis is 1.665 σ
            lim = max(lim, 3.0 * _median(np.hypot(*np.diff(v, axis=0).T)) / 1.665)
        keep = np.hypot(*(v - ref).T) <= lim
        keep[-1] |= not keep.any()  # never empty: the newest pair then
        v = v[keep]
        vx, vy = (_ADD(v, axis=0) / len(v)).tolist()  # ndarray.mean's steps
        sp = math.hypot(vx, vy)
        n = len(v)
        if n >= 2 and sp > 0:
            u = np.array([vx, vy]) / sp
            along, across = v @ u, v @ np.array([-u[1], u[0]])
            s_sp = _std(along, 1) / math.sqrt(n)
            # first order, as motion.compute's direction σ: across-track error / speed
            s_rad = _std(across, 1) / math.sqrt(n) / sp
            s_dir = float(motion.to_degrees(s_rad, "rad"))
        else:
            s_sp, s_dir = self.last.speed_se, self.last.direction_se
        d = float(motion.direction(vx, vy, reference=self.reference)) if sp > 0 else math.nan
        return Recent(vx, vy, sp, d, s_sp, s_dir, n)

    def trajectory_velocity(self) -> tuple[float, float]:
        """Least-squares slope of the measured centroids over time (vx, vy), px/s.

        With two points this is first → last; NaN with one.
        """
        if len(self.history) < 2:
            return math.nan, math.nan
        t = np.array([r["t"] for r in self.history])
        if np.ptp(t) <= 0:
            return math.nan, math.nan
        x = np.array([r["x"] for r in self.history])
        y = np.array([r["y"] for r in self.history])
        tc = t - t.mean()
        den = float(tc @ tc)
        return float(tc @ (x - x.mean()) / den), float(tc @ (y - y.mean()) / den)

    @property
    def trajectory_direction(self) -> float:
        """Direction of the fitted centroid path (deg, reference); NaN before two pairs."""
        vx, vy = self.trajectory_velocity()
        if not (math.isfinite(vx) and math.isfinite(vy)):
            return math.nan
        return float(motion.direction(vx, vy, reference=self.reference))

    @property
    def travel_direction(self) -> float:
        """Direction first → last measured centroid (deg, reference); NaN before two pairs."""
        if len(self.history) < 2:
            return math.nan
        a, b = self.history[0], self.history[-1]
        return float(motion.direction(b["x"] - a["x"], b["y"] - a["y"], reference=self.reference))

    def to_dict(self) -> dict[str, Any]:
        def num(v: float) -> float | None:
            return v if math.isfinite(v) else None

        return {
            "id": self.id,
            "first_t": self.first_t,
            "last_t": self.last_t,
            "age": self.age,
            "hits": self.hits,
            "box": list(self.box),
            "position": list(self.position),
            "velocity": list(self.velocity),
            "speed": num(self.speed),
            "flow_direction": num(self.flow_direction),
            "trajectory_direction": num(self.trajectory_direction),
            "trail": [list(p) for p in self.trail],
            "merged_ids": list(self.merged_ids),
        }

    def cover(self, other: Track) -> None:
        """Grow the filtered box to the union of this box and ``other``'s (absorbing it);
        the velocity stays this track's."""
        ax, ay, aw, ah = self.box
        bx, by, bw, bh = other.box
        x0, y0 = min(ax, bx), min(ay, by)
        x1, y1 = max(ax + aw, bx + bw), max(ay + ah, by + bh)
        s = self.kf.statePost
        s[0, 0], s[1, 0], s[2, 0], s[3, 0] = (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0
        self.kf.statePost = s


class Tracker:
    """Multi-object tracker over :class:`~flowdir.objects.segment.MovingObject` s.

    Parameters
    ----------
    min_hits : int
        Matched pairs in a row before a track is confirmed and gets an id.
    max_misses : int
        Consecutive pairs without a match after which a confirmed track ends.
    trail : int
        Centroids kept in each track's trail.
    iou_weight : float
        Share of ``1 − IoU`` in the assignment cost (the rest: distance to prediction).
    gate_px : float
        Smallest gate, px: a detection farther than the gate from a track's
        prediction (and not overlapping it) cannot be assigned to it.
    reference : str
        Direction reference of the tracks' directions.

    Examples
    --------
    >>> from flowdir.objects.segment import MovingObject
    >>> def obj(x):
    ...     return MovingObject((x - 10, 40, 20, 20), 400.0, (x, 50.0), 100.0, 0.0, 100.0,
    ...                         0.0, 1.0, 1.0, 0.1, 0.1, 25, 4)
    >>> tr = Tracker(min_hits=2)
    >>> for k in range(5):
    ...     live = tr.update([obj(20 + 4 * k)], t=k * 0.04)
    >>> [(t.id, round(t.flow_direction), round(t.speed)) for t in live]
    [(1, 0, 100)]
    """

    def __init__(
        self,
        *,
        min_hits: int = 3,
        max_misses: int = 5,
        trail: int = 30,
        iou_weight: float = 0.5,
        gate_px: float = 16.0,
        reference: str = "right-ccw",
        merge_after: int = 3,
    ) -> None:
        for name, v in (
            ("min_hits", min_hits),
            ("max_misses", max_misses),
            ("trail", trail),
            ("merge_after", merge_after),
        ):
            if not isinstance(v, int) or v < 1:
                raise FlowdirError(f"{name} must be a whole number ≥ 1; got {v!r}")
        if not 0 <= iou_weight <= 1:
            raise FlowdirError(f"iou_weight must be in [0, 1]; got {iou_weight!r}")
        self.min_hits, self.max_misses, self.trail = min_hits, max_misses, trail
        self.iou_weight, self.gate_px = float(iou_weight), float(gate_px)
        self.reference = reference
        self.live: list[Track] = []
        self.finished: list[Track] = []
        self.merge_after = merge_after
        #: (younger id, older id) of every confirmed track merged into an older one
        self.merges: list[tuple[int, int]] = []
        self._together: dict[tuple[int, int], int] = {}  # pairs in a row as one body
        self._next_id = 1
        self._t: float | None = None

    @property
    def tracks(self) -> list[Track]:
        """Every confirmed track, ended or not, by id."""
        return sorted([t for t in self.finished + self.live if t.confirmed], key=lambda t: t.id)

    def update(self, objects: Iterable[MovingObject], *, t: float) -> list[Track]:
        """Feed one pair's objects at time ``t`` (s, increasing); returns the confirmed
        tracks matched in this pair."""
        objs = list(objects)
        dt = 0.0 if self._t is None else t - self._t
        if self._t is not None and dt <= 0:
            raise FlowdirError(f"times must increase; got {t} after {self._t}")
        self._t = t
        for tr in self.live:
            tr.predict(dt)
        objs = self._absorb(objs)
        matched_t, matched_o = self._assign(self.live, objs, dt)
        for i, j in zip(matched_t, matched_o, strict=True):
            self.live[i].correct(objs[j], t, dt)
        hit = set(matched_t)
        keep: list[Track] = []
        for i, tr in enumerate(self.live):
            if i not in hit:
                tr.misses += 1
                if not tr.confirmed or tr.misses >= self.max_misses:
                    if tr.confirmed:
                        self.finished.append(tr)
                    continue
            if not tr.confirmed and tr.hits >= self.min_hits:
                host = self._host(tr, dt)
                if host is not None:  # a piece of a confirmed body: absorbed
                    host.cover(tr)
                    continue
                tr.id, self._next_id = self._next_id, self._next_id + 1
            keep.append(tr)
        used = set(matched_o)
        for j, o in enumerate(objs):
            if j not in used:
                nt = Track(o, t, self.trail, self.reference)
                if self.min_hits <= 1:
                    nt.id, self._next_id = self._next_id, self._next_id + 1
                keep.append(nt)
        self.live = self._merge(keep, dt)
        return [tr for tr in self.live if tr.confirmed and tr.misses == 0]

    def _host(self, tr: Track, dt: float) -> Track | None:
        """The oldest live confirmed track that ``tr`` is one body with, if any."""
        for c in sorted((c for c in self.live if c.confirmed), key=lambda c: c.id):
            if c is not tr and one_body(c, tr, dt, speed_tol=0.25, max_cos=0.5):
                return c
        return None

    def _merge(self, live: list[Track], dt: float) -> list[Track]:
        """Merge each confirmed track that has been one body with an older confirmed
        track for ``merge_after`` pairs in a row into the older one."""
        conf = sorted((t for t in live if t.confirmed and t.misses == 0), key=lambda t: t.id)
        now: dict[tuple[int, int], int] = {}
        gone: set[int] = set()
        for j, young in enumerate(conf):
            for old in conf[:j]:
                if old.id in gone or not one_body(old, young, dt):
                    continue
                key = (young.id, old.id)
                now[key] = self._together.get(key, 0) + 1
                if now[key] >= self.merge_after:
                    old.cover(young)
                    old.merged_ids += [young.id, *young.merged_ids]
                    old.hits += young.hits
                    self.merges.append((young.id, old.id))
                    gone.add(young.id)
                    break
        self._together = {k: v for k, v in now.items() if k[0] not in gone}
        return [t for t in live if t.id not in gone]

    def finish(self) -> list[Track]:
        """End every live track; returns all confirmed tracks."""
        self.finished.extend(t for t in self.live if t.confirmed)
        self.live = []
        return self.tracks

    def _absorb(self, objs: list[MovingObject]) -> list[MovingObject]:
        """A confirmed track takes every detection whose centroid lies in its predicted
        box and that moves as it does, as one detection: pieces of one body (a big
        low-texture car breaks into its windows and edges) stay one object."""
        if len(objs) < 2:
            return objs
        left = list(objs)
        out: list[MovingObject] = []
        for tr in sorted((t for t in self.live if t.confirmed), key=lambda t: (-t.hits, t.id)):
            bx, by, bw, bh = tr.box
            vx, vy = tr.velocity
            ref = tr.last
            inside = [
                o
                for o in left
                if bx <= o.centroid[0] <= bx + bw
                and by <= o.centroid[1] <= by + bh
                and agree(o, _with_velocity(ref, vx, vy))
            ]
            if len(inside) >= 2:
                out.append(merge(inside))
                left = [o for o in left if all(o is not i for i in inside)]
        return out + left

    def _assign(
        self, tracks: list[Track], objs: list[MovingObject], dt: float
    ) -> tuple[list[int], list[int]]:
        """Tracks ↔ detections by :func:`match` on the cost below (gated pairs only)."""
        if not tracks or not objs:
            return [], []
        cost = np.full((len(tracks), len(objs)), np.inf)
        for i, tr in enumerate(tracks):
            px, py = tr.position
            bx, by, bw, bh = tr.box
            tvx, tvy = tr.velocity
            gate = max(self.gate_px, 0.75 * max(bw, bh))
            for j, o in enumerate(objs):
                iou = _iou((bx, by, bw, bh), o.box)
                dist = math.hypot(o.centroid[0] - px, o.centroid[1] - py) / gate
                dv = math.hypot(o.vx - tvx, o.vy - tvy) * dt / gate
                opposite = (
                    o.vx * tvx + o.vy * tvy < 0 and min(o.speed, math.hypot(tvx, tvy)) * dt > 0.5
                )
                if (dist > 1 and iou == 0) or opposite:
                    continue
                cost[i, j] = self.iou_weight * (1 - iou) + (1 - self.iou_weight) * min(dist, 1) + dv
        return match(cost)


def match(cost: np.ndarray, limit: float = _NO_MATCH) -> tuple[list[int], list[int]]:
    """Rows ↔ columns of least total cost where leaving a row or a column unmatched
    costs ``limit / 2``: only pairs cheaper than ``limit`` ever match.

    A rectangular assignment alone matches as many pairs as it can: a track then
    gives its body's detection to a fragment's track and takes a speck at its edge,
    so that both are matched. With the option of no match a track coasts for a pair
    rather than take a detection worse than none.

    The problem splits into the connected groups of pairs cheaper than ``limit``; a
    group with one row or one column is its cheapest pair, and only a group where
    two rows compete for two columns goes to
    :func:`scipy.optimize.linear_sum_assignment` (padded with one dummy per row and
    column), imported then: scipy.optimize costs a third of a second of start-up.

    Examples
    --------
    >>> match(np.array([[0.2, 0.5], [0.3, np.inf]]))  # row 1 has only column 0
    ([0, 1], [1, 0])
    >>> match(np.array([[0.2, 1.5]]))
    ([0], [0])
    """
    ok = np.asarray(cost) < limit
    rows: list[int] = []
    cols: list[int] = []
    seen_r = np.zeros(ok.shape[0], bool)
    for r0 in np.flatnonzero(ok.any(axis=1)):
        if seen_r[r0]:
            continue
        group_r, group_c = {int(r0)}, set()  # the connected group of row r0
        todo = [int(r0)]
        while todo:
            new_c = set(np.flatnonzero(ok[todo].any(axis=0)).tolist()) - group_c
            group_c |= new_c
            todo = (
                []
                if not new_c
                else sorted(
                    set(np.flatnonzero(ok[:, sorted(new_c)].any(axis=1)).tolist()) - group_r
                )
            )
            group_r |= set(todo)
        gr, gc = sorted(group_r), sorted(group_c)
        seen_r[gr] = True
        sub = np.where(ok[np.ix_(gr, gc)], cost[np.ix_(gr, gc)], np.inf)
        if len(gr) == 1 or len(gc) == 1:
            i, j = np.unravel_index(int(np.argmin(sub)), sub.shape)
            rows.append(gr[i])
            cols.append(gc[j])
            continue
        from scipy.optimize import linear_sum_assignment

        nr, nc = sub.shape
        pad = np.full((nr + nc, nc + nr), _BIG)
        pad[:nr, :nc] = np.where(np.isfinite(sub), sub, _BIG)
        pad[nr:, nc:] = 0.0  # dummy with dummy: free
        pad[np.arange(nr), nc + np.arange(nr)] = limit / 2  # row unmatched
        pad[nr + np.arange(nc), np.arange(nc)] = limit / 2  # column unmatched
        for i, j in zip(*linear_sum_assignment(pad), strict=True):
            if i < nr and j < nc and pad[i, j] < limit:
                rows.append(gr[i])
                cols.append(gc[j])
    order = np.argsort(rows, kind="stable")
    return [rows[k] for k in order], [cols[k] for k in order]


def one_body(
    a: Track, b: Track, dt: float, *, speed_tol: float = 0.15, max_cos: float = 0.87
) -> bool:
    """Whether tracks ``a`` and ``b`` look like pieces of one rigid body now: both
    move (over half a pixel in ``dt``), ``b`` goes ``a``'s way (within acos
    ``max_cos``: 30°) at ``a``'s speed along it (within ``speed_tol``; the component
    across is ignored: a small fragment's flow suffers the aperture problem), and
    their boxes overlap or lie one behind the other
    along the motion (gap under half the longer box along it) while overlapping by at
    least half the narrower across it."""
    avx, avy = a.velocity
    bvx, bvy = b.velocity
    sa, sb = math.hypot(avx, avy), math.hypot(bvx, bvy)
    if min(sa, sb) * max(dt, 1e-3) <= 0.5:
        return False
    ux, uy = avx / sa, avy / sa  # ``a``'s way (the older, better measured track)
    along = bvx * ux + bvy * uy  # ``b``'s speed that way
    if along < max_cos * sb or abs(along - sa) > speed_tol * max(sa, along):
        return False

    def span(box: tuple[float, ...], dx: float, dy: float) -> tuple[float, float]:
        x, y, w, h = box
        c = (x + w / 2) * dx + (y + h / 2) * dy
        r = (w * abs(dx) + h * abs(dy)) / 2
        return c - r, c + r

    a0, a1 = span(a.box, ux, uy)
    b0, b1 = span(b.box, ux, uy)
    gap = max(a0, b0) - min(a1, b1)
    if gap > 0.5 * max(a1 - a0, b1 - b0):
        return False
    p0, p1 = span(a.box, -uy, ux)
    q0, q1 = span(b.box, -uy, ux)
    across = min(p1, q1) - max(p0, q0)
    return across >= 0.5 * min(p1 - p0, q1 - q0)


_Q = np.diag([1.0, 1.0, 4.0, 4.0, 25.0, 25.0, 100.0, 100.0]).astype(np.float32)


@functools.lru_cache(maxsize=64, typed=True)
def _predict_mats(dt: float) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The filter's transition matrix and process noise for a step of ``dt`` s (constant
    velocity), made once per ``dt`` (pairs are mostly one frame apart). OpenCV only
    reads them: the tracks may share them."""
    f = np.eye(8, dtype=np.float32)
    f[0, 4] = f[1, 5] = f[2, 6] = f[3, 7] = dt
    q = _Q * max(dt, 1e-3) / 0.04
    f.flags.writeable = q.flags.writeable = False
    return f, q


@functools.lru_cache(maxsize=64, typed=True)
def _measurement_noise(dt: float) -> NDArray[np.float32]:
    """The measurement noise of a detection ``dt`` s after the last pair (OpenCV only
    reads it)."""
    sv = (0.3 / max(dt, 1e-3)) ** 2  # flow velocity noise ≈ 0.3 px per pair
    r = np.diag([4.0, 4.0, 16.0, 16.0, sv, sv]).astype(np.float32)
    r.flags.writeable = False
    return r


def _with_velocity(o: MovingObject, vx: float, vy: float) -> MovingObject:
    """``o`` moving (vx, vy) px/s instead (for comparing a track's velocity)."""
    return MovingObject(
        o.box, o.area, o.centroid, vx, vy, math.hypot(vx, vy), o.direction,
        o.speed_std, o.direction_std, o.speed_se, o.direction_se, o.cells, o.step, o.reference,
    )  # fmt: skip


def _iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    iw = min(ax + aw, bx + bw) - max(ax, bx)
    ih = min(ay + ah, by + bh) - max(ay, by)
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    return inter / (aw * ah + bw * bh - inter)
