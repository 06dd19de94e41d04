"""Moving objects, tracks and counting lines against a synthetic H.264 scene with exact truth."""

from __future__ import annotations

import numpy as np
import pytest

from flowdir.estimators import estimate
from flowdir.field import FlowField
from flowdir.motion import FlowdirError, angle_difference
from flowdir.objects import CountingLine, LineCounter, Tracker, segment
from flowdir.objects.synthetic import ObjectScene, read_gray, score

SCENE = ObjectScene.standard()
LINES = ObjectScene.standard_lines()


@pytest.fixture(scope="module")
def frames():
    return SCENE.frames()


def _run(tmp_path, frames, crf):
    from flowdir.objects.synthetic import write_clip

    path = write_clip(tmp_path / f"scene{crf}.mp4", frames, SCENE.times(), crf=crf)
    gray, times = read_gray(path)
    assert len(gray) == SCENE.n
    tracker, counter = Tracker(), LineCounter(LINES)
    dets, tracked = [], []
    for k in range(len(gray) - 1):
        flow = estimate(gray[k], gray[k + 1], method="fast", dt=times[k + 1] - times[k])
        objs = segment(flow, frames=(gray[k], gray[k + 1]))
        live = tracker.update(objs, t=times[k])
        counter.update(live, t=times[k])
        dets.append(objs)
        tracked.append(live)
    counts = {ln.name: counter.counts(ln.name) for ln in LINES}
    return score(SCENE, dets, tracked, counts, LINES), counter, tracker


@pytest.fixture(scope="module")
def runs(tmp_path_factory, frames):
    tmp = tmp_path_factory.mktemp("objects")
    return {crf: _run(tmp, frames, crf) for crf in (23, 35)}


@pytest.mark.parametrize("crf", [23, 35])
def test_directions_and_speeds_against_truth(runs, crf):
    r = runs[crf][0]
    assert set(r["direction_err"]) == {1, 2, 3, 4}, "every object is found"
    assert r["missed"] <= 0.02 * r["object_pairs"]
    for i, e in r["direction_err"].items():
        assert e <= 2.0, f"object {i}: median direction error {e:.2f}°"
    if crf == 23:
        for i, e in r["speed_err"].items():
            assert e <= 0.03, f"object {i}: median speed error {e:.1%}"
    else:
        # CRF 35 blurs and quantises the motion of the slow object (4: 1.5 px/frame)
        # by ~5 % (a bias, not noise: its track's median is off as much); the
        # others keep their track speed within 3 %.
        for i, e in r["track_speed_err"].items():
            assert e <= (0.08 if i == 4 else 0.03), f"object {i}: track speed error {e:.1%}"
    for i, e in r["track_direction_err"].items():
        assert e <= 2.0, f"object {i}: track direction error {e:.2f}°"


@pytest.mark.parametrize("crf", [23, 35])
def test_counts_exact_and_ids_stable(runs, crf):
    r, counter, tracker = runs[crf]
    assert r["counts"] == r["true_counts"] == {"V": [1, 1], "H": [1, 1]}
    assert r["switches_per_100"] <= 1.0
    assert [t.id for t in tracker.tracks][:4] == [1, 2, 3, 4]
    s = counter.summary()
    assert s[0]["crossings"] == [
        {"heading_deg": 0.0, "count": 1},
        {"heading_deg": 180.0, "count": 1},
    ]
    # crossing times within two pairs of the truth
    true = {(c["line"], c["heading"]): c["time"] for c in SCENE.crossings(LINES)}
    for c in counter.crossings:
        assert abs(c.time - true[(c.line, c.heading)]) <= 2 / SCENE.fps


def test_side_by_side_opposite_objects_are_two(tmp_path, frames, runs):
    # frame 28: objects 1 (→) and 2 (←) pass each other 6 px apart
    from flowdir.objects.synthetic import write_clip

    k = 28
    path = write_clip(tmp_path / "pass.mp4", frames[k : k + 2], [0.0, 0.04], crf=23)
    (g0, g1), _ = read_gray(path)
    objs = segment(estimate(g0, g1, method="fast", dt=0.04), frames=(g0, g1))
    lane = [o for o in objs if 50 < o.centroid[1] < 120]
    assert len(lane) == 2
    right = [o for o in lane if abs(angle_difference(o.direction, 0.0)) <= 2]
    left = [o for o in lane if abs(angle_difference(o.direction, 180.0)) <= 2]
    assert len(right) == len(left) == 1
    assert right[0].centroid[1] < 85 < left[0].centroid[1]  # the upper lane goes right


def test_split_needs_disagreeing_directions():
    dx = np.zeros((64, 64), np.float32)
    dy = np.zeros_like(dx)
    dx[8:24, 8:40], dx[24:40, 8:40] = 3.0, -3.0  # touching bands, opposite ways
    two = segment(FlowField(dx, dy, dt=0.04), floor=1.0, min_area=100)
    assert sorted(round(o.direction) for o in two) == [0, 180]
    dx[24:40, 8:40], dy[24:40, 8:40] = 2.9, 0.6  # 12° apart: one object (a car and its shadow)
    one = segment(FlowField(dx, dy, dt=0.04), floor=1.0, min_area=100)
    assert len(one) == 1 and one[0].area == 32 * 32


def test_min_area_and_min_speed():
    dx = np.zeros((64, 64), np.float32)
    dx[8:16, 8:16] = 2.0  # 64 px²
    dx[32:56, 8:40] = 0.8  # 768 px², 20 px/s
    f = FlowField(dx, np.zeros_like(dx), dt=0.04)
    objs = segment(f, floor=0.5, min_area=100)
    assert [o.area for o in objs] == [768.0]
    assert segment(f, floor=0.5, min_area=100, min_speed=30.0) == []


def test_line_headings():
    assert CountingLine("V", 100, 0, 100, 200).headings() == (0.0, 180.0)
    assert CountingLine("H", 0, 216, 767, 216).headings() == (90.0, -90.0)
    assert CountingLine("H", 0, 216, 767, 216).headings(reference="up-cw") == (0.0, 180.0)


def test_jitter_across_line_counts_once():
    line = CountingLine("V", 50, 0, 50, 100)
    c = LineCounter([line], settle=2)
    xs = [30, 40, 48, 52, 47, 53, 49, 55, 60, 70]  # jitters across the line, then leaves
    for k, x in enumerate(xs):
        c.update([(7, (x, 50.0))], t=k * 0.1)
    assert c.counts("V") == (1, 0)
    one = LineCounter([line], settle=1)  # counting every sign change would give 3 + 2
    for k, x in enumerate(xs):
        one.update([(7, (x, 50.0))], t=k * 0.1)
    assert one.counts("V") == (1, 1)  # still once per heading


def test_passing_beside_the_segment_does_not_count():
    c = LineCounter([CountingLine("S", 50, 0, 50, 40)])
    for k, x in enumerate(range(20, 90, 5)):
        c.update([(1, (x, 80.0))], t=k * 0.1)  # below the segment's end
    assert c.counts("S") == (0, 0)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("L1=0,216,767", ["'L1'", "four numbers"]),
        ("L2=a,b,c,d", ["'L2'"]),
        ("0,1,2,3", ["NAME="]),
        ("P=5,5,5,5", ["'P'", "same point"]),
    ],
)
def test_bad_line_text_is_an_error_naming_it(text, words):
    with pytest.raises(FlowdirError) as e:
        CountingLine.parse(text)
    for w in words:
        assert w in str(e.value)


def test_flux_counts_area_each_way():
    dx = np.zeros((40, 40), np.float32)
    dx[10:20, :] = 2.0  # a 10 px band moving right 2 px per pair
    dx[25:30, :] = -1.0  # a 5 px band moving left
    f = FlowField(dx, np.zeros_like(dx), dt=0.5)
    line = CountingLine("V", 20, 0, 20, 39)
    right, left = line.flux(f, floor=0.5)
    assert right == pytest.approx(10 * 4.0, rel=0.1) and left == pytest.approx(5 * 2.0, rel=0.2)
    c = LineCounter([line])
    c.add_flux(f)
    assert c.summary()[0]["flux_px2"] == pytest.approx([right * 0.5, left * 0.5])


def test_track_against_expected_direction():
    from flowdir.objects.segment import MovingObject

    def obj(x, vx):
        return MovingObject(
            (x - 10, 40, 20, 20),
            400.0,
            (x, 50.0),
            vx,
            0.0,
            abs(vx),
            0.0 if vx > 0 else 180.0,
            1.0,
            1.0,
            0.1,
            0.1,
            25,
            4,
        )

    tr = Tracker(min_hits=2)
    for k in range(30):  # 1.2 s moving left at 100 px/s
        tr.update([obj(200 - 4 * k, -100.0)], t=k * 0.04)
    # the pipeline judges each confirmed track with the alert state machine of
    # flowdir.video.temporal over its per-pair flow directions (objects do not import video)
    from flowdir.video.temporal import AlertTracker, Expectation

    def against(center, tolerance, alert_after):
        out = []
        for t in tr.live:
            alert = AlertTracker(Expectation(center, tolerance, min_duration=alert_after))
            on = False
            for r in t.history:
                on = alert.update(r["t"], r["direction"], r["speed"])
            out += [t.id] if on and t.confirmed else []
        return out

    assert against(0, 45, 1.0) == [1]
    assert against(0, 45, 2.0) == []
    assert against(180, 45, 0.5) == []
    t = tr.tracks[0]
    assert abs(t.trajectory_direction) == pytest.approx(180.0, abs=1e-6)
    assert t.flow_direction == pytest.approx(180.0)
    assert len(t.trail) == 30


# --- fragments of one body, travel direction (issue 12) -------------------------------


def _det(x, y, w, h, vx, vy):
    """A detection: box (x, y, w, h) top-left, px, moving (vx, vy) px/s."""
    from flowdir.objects.segment import MovingObject

    return MovingObject(
        (x, y, w, h), float(w * h), (x + w / 2, y + h / 2), vx, vy, float(np.hypot(vx, vy)),
        0.0, 1.0, 1.0, 0.1, 0.1, 25, 4,
    )  # fmt: skip


def test_fragment_of_a_confirmed_body_is_absorbed_not_confirmed():
    """A rear half that appears 20 px behind a confirmed car (same speed up the screen,
    a flow velocity off sideways as a small fragment's is) never gets its own id."""
    tr = Tracker(min_hits=3)
    for k in range(12):
        y = 300 - 4 * k  # 100 px/s up at 25 fps
        dets = [_det(100, y, 60, 50, 0.0, -100.0)]
        if k >= 4:
            dets.append(_det(105, y + 70, 50, 40, 35.0, -95.0))
        tr.update(dets, t=k * 0.04)
    assert [t.id for t in tr.tracks] == [1]


def test_two_cars_one_behind_the_other_at_different_speeds_stay_two():
    tr = Tracker(min_hits=3)
    for k in range(12):
        tr.update(
            [_det(100, 300 - 4 * k, 60, 50, 0, -100), _det(100, 380 - 3 * k, 60, 50, 0, -75)],
            t=k * 0.04,
        )
    assert [t.id for t in tr.tracks] == [1, 2]


def test_opposite_neighbours_are_never_one_body():
    tr = Tracker(min_hits=3)
    for k in range(12):
        tr.update(
            [_det(100, 300 - 4 * k, 60, 50, 0, -100), _det(100, 200 + 4 * k, 60, 50, 0, 100)],
            t=k * 0.04,
        )
    assert [t.id for t in tr.tracks] == [1, 2]


def test_confirmed_fragments_moving_together_merge_and_count_once():
    """Front and rear halves of one body confirmed as two tracks (the rear's flow read
    too slow at first, so it was not absorbed) merge once they have moved alike for
    merge_after pairs; the line counts the body once, with the older track's id."""
    from flowdir.objects.stage import ObjectStage

    st = ObjectStage([CountingLine("H", 0, 180, 639, 180)])
    for k in range(40):
        y = 300 - 5 * k  # 125 px/s up
        dets = [_det(100, y, 60, 50, 0, -125), _det(100, y + 70, 60, 40, 0, -60 if k < 6 else -125)]
        st.update(dets, t=k * 0.04, dt=0.04)
    st.finish()
    assert st.tracker.merges == [(2, 1)]
    assert [t.id for t in st.tracker.tracks] == [1]
    assert st.counter.counts("H") == (1, 0)


def test_merge_keeps_one_crossing_when_both_fragments_counted():
    c = LineCounter([CountingLine("H", 0, 100, 200, 100)], settle=1)
    for k, y in enumerate([120, 110, 95, 90]):
        c.update([(1, (50.0, float(y))), (2, (50.0, float(y + 30)))], t=k * 0.1)
    c.update([(1, (50.0, 80.0)), (2, (50.0, 90.0))], t=0.4)  # 2 crosses too
    assert c.counts("H") == (2, 0)
    removed = c.alias(2, 1)
    assert len(removed) == 1 and c.counts("H") == (1, 0)
    c.update([(1, (50.0, 70.0))], t=0.5)
    assert c.counts("H") == (1, 0)


def test_crossing_against_the_tracks_travel_does_not_count():
    """A walker going right (+x) whose limb fragment swings back across a vertical line:
    the track's life says it goes right, so the leftward crossing counts nothing, and
    the rightward one counts once."""
    from flowdir.objects.tracks import Track

    c = LineCounter([CountingLine("V", 100, 0, 100, 200)], settle=1)
    tr = Track(_det(60, 90, 20, 20, 50.0, 0.0), 0.0, 10, "right-ccw")
    tr.id = 1
    xs = [80, 92, 104, 112, 96, 90, 104, 118]  # crosses right, jumps back, right again
    for k, x in enumerate(xs[1:], start=1):
        tr.correct(_det(x - 10, 90, 20, 20, 50.0, 0.0), k * 0.1, 0.1)
        tr.kf.statePost[0, 0] = x  # the centroid, as measured
        c.update([tr], t=k * 0.1)
    assert c.counts("V") == (1, 0)


def test_track_confirmed_at_the_line_counts_from_where_it_was_first_seen():
    """A track first seen at x = 215.6 (right of V) that is handed to the counter only
    when it is within the 1 px margin (x = 200.7, confirmed there) and goes on left:
    it started on the right, so its crossing heading 180° counts."""
    from flowdir.objects.tracks import Track

    c = LineCounter([CountingLine("V", 200, 0, 200, 239)], settle=2)
    tr = Track(_det(215.6 - 10, 90, 20, 20, -100.0, 0.0), 0.0, 10, "right-ccw")
    for k, x in enumerate([210.6, 205.6, 200.7], start=1):  # tentative: not counted yet
        tr.correct(_det(x - 10, 90, 20, 20, -100.0, 0.0), k * 0.05, 0.05)
    tr.id = 1
    for k, x in enumerate([200.7, 195.7, 190.7, 185.7, 180.7], start=3):
        if k > 3:
            tr.correct(_det(x - 10, 90, 20, 20, -100.0, 0.0), k * 0.05, 0.05)
        tr.kf.statePost[0, 0] = x  # the centroid, as measured
        c.update([tr], t=k * 0.05)
    assert c.counts("V") == (0, 1)


def test_crossing_waits_until_the_track_has_travelled():
    """A track first seen just before the line counts its crossing once it has gone far
    enough, even though it was already on the far side then."""
    c = LineCounter([CountingLine("H", 0, 100, 200, 100)], settle=1)
    ys = [104, 98, 94, 90, 80, 70]
    for k, y in enumerate(ys):
        c.update([(1, (50.0, float(y)))], t=k * 0.1, ready=lambda item, k=k: k >= 4)
    assert c.counts("H") == (1, 0)


def test_a_body_keeps_its_detection_rather_than_match_more_pairs():
    """A walker's feet, confirmed as their own slower track just below the body's box,
    and a speck at the body's edge: the body's track keeps the body's detection (the
    feet's track coasts, the speck starts nothing) instead of taking the speck so that
    both tracks are matched (the one-by-one clip's line-A double count, issue 12)."""
    tr = Tracker(min_hits=3)
    for k in range(10):  # 60 px/s up at 10 fps; the feet at 25 px/s from pair 6
        y = 60 - 6 * k
        dets = [_det(360, y, 180, 340, 0.0, -60.0)]
        if k >= 6:
            dets.append(_det(440, y + 320, 70, 40, 0.0, -25.0))
        tr.update(dets, t=k * 0.1)
    assert [t.id for t in tr.live if t.confirmed] == [1, 2]
    body, speck = _det(360, 0, 180, 340, 0.0, -60.0), _det(396, 330, 24, 12, 0.0, -15.0)
    live = tr.update([body, speck], t=1.0)
    assert [(t.id, t.last.area) for t in live] == [(1, body.area)]


class _Body:
    """A stand-in track: id, centroid ``position``, ``box`` (x, y, w, h) and a
    ``history`` starting where it was first seen, moving (vx, vy) px/s."""

    def __init__(self, tid, x, y, w, h, vx, vy):
        self.id, self.w, self.h = tid, w, h
        self.history = [{"x": x, "y": y, "vx": vx, "vy": vy}]
        self.move(x, y)

    def move(self, x, y):
        self.position = (x, y)
        self.box = (x - self.w / 2, y - self.h / 2, self.w, self.h)


def test_a_fragment_inside_a_body_that_crossed_counts_nothing():
    """A walker (160×320 box) and the track of their feet (60×30, at the box's bottom)
    both cross line A up the screen: one body, one crossing (one-by-one, issue 12)."""
    c = LineCounter([CountingLine("A", 0, 300, 560, 300)])
    body = _Body(1, 300, 380, 160, 320, 0, -60)
    feet = _Body(2, 300, 520, 60, 30, 0, -60)
    for k in range(40):
        body.move(300, 380 - 6 * k)
        feet.move(300, 520 - 6 * k)
        c.update([body, feet], t=k * 0.1)
    assert c.counts("A") == (1, 0)
    assert [x.track_id for x in c.crossings] == [1]


def test_two_walkers_side_by_side_count_two():
    c = LineCounter([CountingLine("A", 0, 300, 560, 300)])
    left, right = _Body(1, 200, 380, 80, 200, 0, -60), _Body(2, 290, 380, 80, 200, 0, -60)
    for k in range(30):
        left.move(200, 380 - 6 * k)
        right.move(290 + 2, 380 - 6 * k)  # their boxes touch, never overlap much
        c.update([left, right], t=k * 0.1)
    assert c.counts("A") == (2, 0)


def _best_total(cost, limit=1.0):
    """Least total cost by enumerating every partial matching (rows × columns ≤ 4 × 4):
    a matched pair costs its entry, an unmatched row or column ``limit / 2``."""
    import itertools

    nr, nc = cost.shape
    best = (nr + nc) * limit / 2
    for choice in itertools.product(range(-1, nc), repeat=nr):
        used = [c for c in choice if c >= 0]
        if len(used) != len(set(used)):
            continue
        total = sum(cost[r, c] for r, c in enumerate(choice) if c >= 0)
        best = min(best, total + (nr + nc - 2 * len(used)) * limit / 2)
    return best


def test_match_is_the_least_cost_partial_matching():
    from flowdir.objects.tracks import match

    rng = np.random.default_rng(12)
    for _ in range(300):
        nr, nc = rng.integers(1, 5, size=2)
        cost = rng.uniform(0.0, 1.6, (nr, nc))
        cost[rng.random((nr, nc)) < 0.4] = np.inf  # pairs outside the gate
        rows, cols = match(cost)
        assert len(set(rows)) == len(rows) and len(set(cols)) == len(cols)
        assert all(cost[r, c] < 1.0 for r, c in zip(rows, cols, strict=True))
        total = cost[rows, cols].sum() + (nr + nc - 2 * len(rows)) * 0.5
        assert total == pytest.approx(_best_total(cost), abs=1e-9)


def _path_scene(kind):
    """One 30×30 textured square that turns (4 px/frame right, then a steady 90° turn
    to down over frames 12–32) or accelerates (2 → 6 px/frame over frames 12–24), and
    its true velocity per pair (px/s)."""
    import math
    from dataclasses import dataclass

    from flowdir.objects.synthetic import SceneObject

    @dataclass(frozen=True)
    class OnPath(SceneObject):
        def centre(self, k):
            if kind == "turn":
                sp, k0, k1 = 4.0, 12, 32
                r = sp * (k1 - k0) / (math.pi / 2)
                if k <= k0:
                    return self.x0 + sp * k, self.y0
                if k <= k1:
                    a = (k - k0) / (k1 - k0) * math.pi / 2
                    return self.x0 + sp * k0 + r * math.sin(a), self.y0 + r * (1 - math.cos(a))
                return self.x0 + sp * k0 + r, self.y0 + r + sp * (k - k1)
            k0, k1, v0, v1 = 12, 24, 2.0, 6.0
            u = min(max(k - k0, 0), k1 - k0)
            acc = (v1 - v0) / (k1 - k0)
            return self.x0 + v0 * min(k, k0) + v0 * u + acc * u * u / 2 + v1 * max(k - k1, 0), (
                self.y0
            )

    y0 = 50.0 if kind == "turn" else 120.0
    o = OnPath(1, "rect", 30, 30, 40.0 if kind == "turn" else 30.0, y0, 4.0, 0.0, 11, 80.0)
    scene = ObjectScene((240, 320), 44, 25.0, (o,), 0)

    def truth(k):
        (xa, ya), (xb, yb) = o.centre(k), o.centre(k + 1)
        return (xb - xa) * scene.fps, (yb - ya) * scene.fps, o.centre(k)

    return scene, truth


# CRF 35 biases a 2 px/frame object's flow speed low by ~10 % (the flow's accuracy, not
# the rows' smoothing, which is what the acceleration test is about): CRF 23 there
CRF_PATH = {"turn": 35, "accelerate": 23}


@pytest.fixture(scope="module")
def path_rows(tmp_path_factory):
    """Per kind: pair → (row, true vx, vy) from the object rows (H.264 at CRF_PATH)."""
    import math

    from flowdir.objects.stage import ObjectStage

    tmp = tmp_path_factory.mktemp("paths")
    out = {}
    for kind in ("turn", "accelerate"):
        scene, truth = _path_scene(kind)
        gray, times = read_gray(scene.write(tmp / f"{kind}.mp4", crf=CRF_PATH[kind]))
        stage = ObjectStage([])
        got = {}
        for k in range(len(gray) - 1):
            flow = estimate(gray[k], gray[k + 1], method="fast", dt=times[k + 1] - times[k])
            live, cr = stage.update(
                segment(flow, frames=(gray[k], gray[k + 1])), t=times[k], dt=1 / scene.fps
            )
            rows = stage.rows(live, cr, t=times[k], pair=k, frame=k)
            vx, vy, (cx, cy) = truth(k)
            if rows:
                r = min(rows, key=lambda r: math.hypot(r["cx"] - cx, r["cy"] - cy))
                got[k] = (r, vx, vy)
        out[kind] = got
    return out


def _errs(got, pairs, reference="right-ccw"):
    """|direction error| (deg) and |speed error| (share) of the rows at ``pairs``."""
    import math

    from flowdir.motion import direction

    d = [
        abs(float(angle_difference(got[k][0]["direction_deg"], float(direction(vx, vy)))))
        for k in pairs
        if k in got
        for vx, vy in [got[k][1:]]
    ]
    s = [abs(got[k][0]["speed"] / math.hypot(*got[k][1:]) - 1) for k in pairs if k in got]
    assert len(d) >= 0.8 * len(pairs), f"rows at {sorted(set(pairs) & set(got))} of {pairs}"
    return np.array(d), np.array(s)


def test_row_velocity_follows_a_turn(path_rows):
    """A row's velocity is the track's over its last 0.3 s (CRF 35): straight, it is
    within 2° / 3 %; in a steady 112°/s turn it lags by ~2 pairs (median ≤ 10°; a plain
    0.3 s mean lags 4 pairs: 15.9°, fails), and 4 pairs after the turn ends it is
    within 2° again."""
    got = path_rows["turn"]
    d, s = _errs(got, range(4, 12))
    assert np.median(d) <= 2 and np.median(s) <= 0.03, (d, s)
    d, _ = _errs(got, range(14, 32))
    assert np.median(d) <= 10 and d.max() <= 15, d
    d, s = _errs(got, range(36, 43))
    assert d.max() <= 2 and np.median(s) <= 0.03, (d, s)
    assert all(r["pair_speed"] > 0 and r["pairs_averaged"] >= 1 for r, *_ in got.values())


def test_row_speed_follows_an_acceleration(path_rows):
    """2 → 6 px/frame over 0.48 s (CRF 23): before it and from 2 pairs (0.08 s) after
    it ends, the rows' speed is within 3 % (median) and 5 % (every row) of the truth
    (a plain 0.3 s mean is still 6 % slow then: fails)."""
    got = path_rows["accelerate"]
    for pairs in (range(4, 12), range(26, 43)):
        d, s = _errs(got, pairs)
        assert np.median(s) <= 0.03 and s.max() <= 0.05 and np.median(d) <= 2, (pairs, d, s)


def test_median_std_bit_for_bit() -> None:
    """segment._median / _std (one sort; np.std's own steps) give numpy's bits exactly,
    signed zeros, ties and NaN included: the objects' numbers must not move by an ulp."""
    from flowdir.objects.segment import _median, _std

    rng = np.random.default_rng(7)
    pool = np.array([0.0, -0.0, 1.0, -1.0, 0.1, 0.2, 0.30000000000000004, 5e-324])
    for it in range(3000):
        n = int(rng.integers(1, 30))
        a = rng.choice(pool, n) if it % 2 else rng.normal(size=n) * 10 ** rng.uniform(-4, 3)
        assert np.float64(_median(a)).tobytes() == np.float64(np.median(a)).tobytes(), a
        assert np.float64(_std(a)).tobytes() == np.float64(a.std()).tobytes(), a
        if n > 1:
            assert np.float64(_std(a, 1)).tobytes() == np.float64(a.std(ddof=1)).tobytes(), a
    assert np.isnan(_median(np.array([1.0, np.nan, 2.0])))
