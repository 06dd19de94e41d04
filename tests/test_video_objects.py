"""Objects in the video pipeline: rows, tracks, counting lines, still pairs, per-object
alerts, source pixels whatever --scale; on synthetic H.264 scenes with exact truth."""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict

import numpy as np
import pytest
from click.testing import CliRunner

from flowdir.cli import cli
from flowdir.motion import angle_difference
from flowdir.objects import CountingLine
from flowdir.objects.synthetic import ObjectScene, write_clip
from flowdir.video import AnalysisOptions, OptionError, analyze_video
from flowdir.video.pipeline import COUNT_COLUMNS, OBJECT_COLUMNS

SCENE = ObjectScene.standard()
LINES = ["V=200,0,200,239", "H=0,200,319,200"]
REQUIRED = {"t", "frame", "id", "x", "y", "w", "h", "direction_deg", "speed", "area"}


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("scenes")
    return {crf: SCENE.write(tmp / f"scene{crf}.mp4", crf=crf) for crf in (18, 23, 35)}


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _errors(rows, scene=SCENE, k=1.0):
    """Per truth object: median |direction error| (deg) and |speed error| (share) of the
    object rows matched to it (centroid within half its box), and id switches."""
    by_frame = defaultdict(list)
    for r in rows:
        by_frame[int(r["frame"])].append(r)
    d_err, s_err, last, switches, pairs = defaultdict(list), defaultdict(list), {}, 0, 0
    for f, rs in sorted(by_frame.items()):
        for tj in scene.truth(f):
            pairs += 1
            cx, cy = tj["centre"]
            near = [
                r
                for r in rs
                if math.hypot(float(r["cx"]) - cx * k, float(r["cy"]) - cy * k)
                <= 0.5 * max(tj["box"][2], tj["box"][3]) * k
            ]
            if not near:
                continue
            r = min(
                near, key=lambda r: math.hypot(float(r["cx"]) - cx * k, float(r["cy"]) - cy * k)
            )
            d_err[tj["id"]].append(
                abs(float(angle_difference(float(r["direction_deg"]), tj["direction"])))
            )
            s_err[tj["id"]].append(abs(float(r["speed"]) / (tj["speed"] * k) - 1))
            if tj["id"] in last and last[tj["id"]] != r["id"]:
                switches += 1
            last[tj["id"]] = r["id"]
    med = {i: float(np.median(v)) for i, v in d_err.items()}
    spd = {i: float(np.median(v)) for i, v in s_err.items()}
    return med, spd, 100.0 * switches / max(pairs, 1)


def _video(args):
    res = CliRunner().invoke(cli, ["video", *args, "--quiet"], catch_exceptions=False)
    return res


# --- the options ---------------------------------------------------------------------


def test_options_objects_lines_round_trip():
    o = AnalysisOptions.parse(
        {"line": LINES, "min_area": "50", "min_speed": 2, "objects": "true", "count_bin": "5"}
    )
    assert [ln.name for ln in o.lines] == ["V", "H"] and o.lines[0].x1 == 200
    assert (o.min_area, o.min_speed, o.objects, o.count_bin) == (50.0, 2.0, True, 5.0)
    assert AnalysisOptions.parse(o.to_dict()) == o
    assert o.to_dict()["line"] == LINES
    unnamed = AnalysisOptions.parse({"line": "1,2,3,4"})
    assert unnamed.lines[0].name == "line1"


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"line": "L=1,2"}, "line"),
        ({"line": "L=1,2,1,2"}, "line"),
        ({"line": ["A=0,0,1,1", "A=0,0,2,2"]}, "line"),
        ({"line": 5}, "line"),
        ({"min_area": "-1"}, "min_area"),
        ({"min_area": "x"}, "min_area"),
        ({"min_speed": -0.5}, "min_speed"),
        ({"count_bin": 0}, "count_bin"),
        ({"objects": "maybe"}, "objects"),
    ],
)
def test_bad_object_options_name_their_field(kw, field):
    with pytest.raises(OptionError) as info:
        AnalysisOptions.parse(kw)
    assert info.value.field == field


def test_line_outside_the_frame_is_refused_before_the_work(clips):
    with pytest.raises(OptionError) as info:
        analyze_video(clips[23], lines=(CountingLine("X", 0, 10, 400, 10),), max_frames=3)
    assert info.value.field == "line" and "outside" in str(info.value)


# --- end to end on the synthetic scenes ------------------------------------------------


@pytest.mark.parametrize(
    "crf",
    [
        18,
        23,
        35,
    ],
)
def test_objects_rows_directions_speeds_counts(tmp_path, clips, crf):
    o, c = tmp_path / "o.csv", tmp_path / "c.csv"
    args = [str(clips[crf]), "--objects", str(o), "--counts", str(c), "--count-bin", "1"]
    res = _video([*args, "--line", LINES[0], "--line", LINES[1], "--json"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    rows = _read_csv(o)
    assert rows and REQUIRED <= set(rows[0]) and list(rows[0]) == list(OBJECT_COLUMNS)
    assert {r["speed_unit"] for r in rows} == {"px/s"}
    med, spd, switches = _errors(rows)
    assert set(med) == {1, 2, 3, 4}, "every object has rows"
    for i in med:
        assert med[i] <= 2.0, f"object {i}: median direction error {med[i]:.2f}°"
        # rows carry the track's recent velocity (≤ 0.3 s), which averages out the
        # encoder's per-frame jitter (directions 0.44° worst at CRF 35); what is left at
        # CRF 35 is the flow's bias on the slow object 4 (1.5 px/frame: its pairs read
        # ~5 % slow even over two intervals; rows 3.6 %), so 8 % there (a known gap)
        assert spd[i] <= (0.08 if crf == 35 else 0.03), f"object {i}: {spd[i]:.1%}"
    assert switches <= 1.0
    assert s["lines"] == [
        {
            "name": "V",
            "x1": 200.0,
            "y1": 0.0,
            "x2": 200.0,
            "y2": 239.0,
            "crossings": [{"heading_deg": 0.0, "count": 1}, {"heading_deg": 180.0, "count": 1}],
        },
        {
            "name": "H",
            "x1": 0.0,
            "y1": 200.0,
            "x2": 319.0,
            "y2": 200.0,
            "crossings": [{"heading_deg": 90.0, "count": 1}, {"heading_deg": -90.0, "count": 1}],
        },
    ]
    counts = _read_csv(c)
    assert list(counts[0]) == list(COUNT_COLUMNS)
    assert sum(int(r["count"]) for r in counts) == 4
    assert {r["line"] for r in counts} == {"V", "H"}
    assert s["tracks"] and all(t["id"] >= 1 for t in s["tracks"])
    crossed = {n for r in rows for n in r["crossed"].split(";") if n}
    assert crossed == {"V", "H"}


def test_scale_keeps_source_pixels(tmp_path, clips):
    """--scale 0.5: rows in source pixels and px/s (objects 1-3 found at half size; the
    slow object 4, 25×15 px there, is not: at b70950a worst 1.25° / 4.4 %)."""
    o = tmp_path / "o.csv"
    res = _video([str(clips[23]), "--scale", "0.5", "--objects", str(o), "--json",
                  "--line", LINES[0], "--line", LINES[1]])  # fmt: skip
    assert res.exit_code == 0, res.output
    rows = _read_csv(o)
    med, spd, _ = _errors(rows)  # truth in source pixels, unscaled
    assert set(med) >= {1, 2, 3}
    for i in med:
        assert med[i] <= 3.0
        assert spd[i] <= 0.10, f"object {i}: speed {spd[i]:.1%} off (source px/s expected)"
    boxes = [float(r["w"]) for r in rows]
    assert max(boxes) > 30  # source-pixel widths (40–50 px objects), not halved
    s = json.loads(res.stdout)
    assert [c["count"] for c in s["lines"][0]["crossings"]] == [1, 1]


def test_frozen_clip_is_still(tmp_path):
    frame = SCENE.frame(0)
    path = write_clip(tmp_path / "still.mp4", [frame] * 30, [k / 25 for k in range(30)], crf=28)
    o, e = tmp_path / "o.csv", tmp_path / "e.csv"
    res = _video([str(path), "--objects", str(o), "--events", str(e), "--expect", "0±30",
                  "--line", LINES[0], "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert s["dominant_direction_deg"] is None
    assert s["alerts"] == 0 and s["tracks"] == []
    assert s["still_s"] == pytest.approx(s["duration_s"], abs=1e-6)
    assert _read_csv(o) == []
    r = analyze_video(path, max_frames=10)
    assert all(row["direction_deg"] is None and row["speed"] == 0 for row in r.rows)


def test_track_against_expectation_raises_a_per_object_alert(tmp_path, clips):
    e = tmp_path / "e.csv"
    # objects 1 (→, 0°) and 2 (←, 180°) pass; expecting 0±45 for 0.3 s: object 2 is against
    res = _video([str(clips[23]), "--events", str(e), "--expect", "0±45",
                  "--alert-after", "0.3", "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    evs = _read_csv(e)
    per_object = [r for r in evs if r["track_id"]]
    assert per_object, evs
    ids = {int(r["track_id"]) for r in per_object}
    tracks = {t["id"]: t for t in json.loads(res.stdout)["tracks"]}
    for i in ids:
        assert abs(float(angle_difference(tracks[i]["direction_deg"], 0.0))) > 45
    assert any(
        abs(float(angle_difference(float(r["direction_deg"]), 180))) < 10 for r in per_object
    )


def test_no_objects_turns_them_off(tmp_path, clips):
    r = analyze_video(clips[23], objects=False, lines=(CountingLine.parse(LINES[0]),))
    assert r.summary["tracks"] == [] and r.summary["objects"]["rows"] == 0
    flux = r.summary["flux"][0]["headings"]
    assert flux[0]["px2"] > 0 and flux[1]["px2"] > 0  # the flux needs no objects
    with pytest.raises(OptionError):
        analyze_video(clips[23], objects=False, objects_out=tmp_path / "o.csv")


@pytest.mark.parametrize("crf", [18, 35])
def test_big_low_texture_cars_one_track_each_counts_exact(tmp_path, crf):
    """ObjectScene.cars: big low-texture cars (front and rear halves, windows, shadows,
    an exposure dip) are one track per car and the line counts equal the truth."""
    scene = ObjectScene.cars()
    clip = scene.write(tmp_path / f"cars{crf}.mp4", crf=crf)
    lines = scene.cars_lines()
    opts = AnalysisOptions.parse(
        {"method": "fast", "line": [f"{ln.name}={ln.x1},{ln.y1},{ln.x2},{ln.y2}" for ln in lines]}
    )
    s = analyze_video(str(clip), opts, keep_rows=False).summary
    truth = scene.crossings(lines)
    got = {c["heading_deg"]: c["count"] for c in s["lines"][0]["crossings"]}
    want = {h: sum(1 for c in truth if c["heading_deg"] == h) for h in got}
    assert got == want
    assert len(s["tracks"]) == len(scene.objects), s["tracks"]


def test_annotated_video_draws_the_tracks(tmp_path, clips):
    import av

    from flowdir import viz

    a, o = tmp_path / "a.mp4", tmp_path / "o.csv"
    analyze_video(clips[18], annotate=a, objects_out=o, lines=(CountingLine.parse(LINES[0]),))
    rows = _read_csv(o)
    assert rows

    def frames(path):
        with av.open(str(path)) as c:
            return [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]

    drawn, plain = frames(a), frames(clips[18])

    def hits(imgs):
        """Object rows whose box's bottom edge (±4 px) has the track's colour (H.264: ±40)."""
        n = 0
        for r in rows:
            x, y, w, h = (float(r[k]) for k in "xywh")
            band = imgs[int(r["pair"])][
                max(0, int(y + h) - 4) : int(y + h) + 5, int(x + w / 4) : int(x + 3 * w / 4)
            ].astype(float)
            col = np.array(viz.track_color(int(r["id"])), float)
            n += band.size > 0 and np.abs(band - col).max(axis=2).min() < 40
        return n / len(rows)

    assert hits(drawn) >= 0.8 and hits(plain) < 0.2


def test_per_object_alert_ends_with_its_track(tmp_path):
    from flowdir.objects.synthetic import SceneObject

    # object A goes left (against 0±45) and leaves the frame at about 1.3 s; B goes
    # right until the clip's end
    objs = (
        SceneObject(1, "rect", 40, 24, 200, 70, -6.0, 0.0, 3),
        SceneObject(2, "rect", 40, 24, 40, 170, 3.0, 0.0, 5),
    )
    clip = ObjectScene((240, 320), 60, 25.0, objs).write(tmp_path / "s.mp4", crf=18)
    e = tmp_path / "e.csv"
    r = analyze_video(clip, events=e, expect="0±45", alert_after=0.3)
    tracks = {t["id"]: t for t in r.summary["tracks"]}
    evs = [x for x in _read_csv(e) if x["track_id"]]
    assert evs
    end = r.summary["duration_s"]
    for x in evs:
        tr = tracks[int(x["track_id"])]
        if x["end"] == "":  # open only when its track is alive at the clip's end
            assert tr["t_end"] >= end - 0.1, (x, tr)
        else:
            assert float(x["end"]) == pytest.approx(tr["t_end"])
    closed = [x for x in evs if x["end"] != ""]
    assert closed and float(closed[0]["end"]) < end - 0.5  # the left-goer's, mid-clip


# --- segmentation on closed-form flows and rendered frames -----------------------------


def test_split_does_not_depend_on_opencvs_rng():
    """A vortex (every direction at once) is split the same way whatever the state of
    OpenCV's per-thread RNG (k-means++ seeds from it; pool threads differ)."""
    import cv2

    from flowdir.field import FlowField
    from flowdir.objects import segment

    ys, xs = np.mgrid[0:96, 0:96].astype(np.float32) - 47.5
    disc = np.hypot(xs, ys) < 40
    flow = FlowField(np.where(disc, -ys / 10, 0), np.where(disc, xs / 10, 0), dt=0.04)
    seen = set()
    for seed in range(6):
        cv2.setRNGSeed(seed)
        seen.add(tuple((o.box, round(o.direction, 6)) for o in segment(flow, mask=disc)))
    assert len(seen) == 1 and len(next(iter(seen))) >= 2


def test_frame_before_gives_the_displacement_over_two_intervals():
    """A textured square at x = 100, 103.6, 106 px in three frames (the middle one put
    0.6 px ahead, as strong compression jitters a decoded object): the pair says 2.4
    px, the two intervals 3 px per frame (75 px/s at 25 fps)."""
    from flowdir.field import FlowField
    from flowdir.objects import segment
    from flowdir.objects.synthetic import SceneObject

    def frame(x):
        obj = SceneObject(1, "rect", 40, 40, x, 80, 0.0, 0.0, 7, 150.0)
        return ObjectScene((160, 220), 1, 25.0, (obj,)).frame(0).round().astype(np.uint8)

    before, f0, f1 = frame(100.0), frame(103.6), frame(106.0)
    mask = np.zeros((160, 220), bool)
    mask[60:100, 84:124] = True  # the square at frame 0 (and where it goes)
    dx = np.where(mask, 2.4, 0.0).astype(np.float32)
    flow = FlowField(dx, np.zeros_like(dx), dt=0.04)
    (pair,) = segment(flow, mask=mask, frames=(f0, f1))
    (two,) = segment(flow, mask=mask, frames=(f0, f1), before=(before, 0.04))
    assert pair.speed == pytest.approx(60.0, rel=0.03)
    assert two.speed == pytest.approx(75.0, rel=0.015)
    assert abs(float(angle_difference(two.direction, 0.0))) < 0.5


def test_refined_velocity_is_the_objects_own_under_a_panning_camera():
    """The scene moves 4 px left per frame (the camera pans right), a square 1 px left:
    3 px/frame right of the background (75 px/s at 25 fps), not LK's −1 px on screen."""
    from flowdir.camera import CameraMotion
    from flowdir.field import FlowField
    from flowdir.objects import segment
    from flowdir.objects.synthetic import SceneObject

    scene = ObjectScene(
        (160, 220),
        2,
        25.0,
        (
            SceneObject(1, "rect", 400, 300, 110, 80, -4.0, 0.0, 3, 110.0),  # the background
            SceneObject(2, "rect", 40, 40, 110, 80, -1.0, 0.0, 7, 150.0),
        ),
    )
    f0, f1 = (scene.frame(k).round().astype(np.uint8) for k in (0, 1))
    mask = np.zeros((160, 220), bool)
    mask[60:100, 88:132] = True
    dx = np.where(mask, -1.0, -4.0).astype(np.float32)
    flow = FlowField(dx, np.zeros_like(dx), dt=0.04)
    m = [[1.0, 0.0, -4.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    cam = CameraMotion("affine", m, -4.0, 0.0, 100.0, 180.0, 0.0, 1.0, 1.0, kind="pan")
    (obj,) = segment(flow, mask=mask, frames=(f0, f1), camera=cam)
    assert obj.vx == pytest.approx(75.0, rel=0.02) and abs(obj.vy) < 1.0
