"""Video: true timestamps, known motion recovered, alerts, broken inputs, exports."""

from __future__ import annotations

import csv
import json
import math
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from _clips import constant_motion_clip, moving_texture, write_clip

from flowdir import video
from flowdir._results import ROW_TYPES
from flowdir.field import Region
from flowdir.motion import FlowdirError
from flowdir.video import ROW_COLUMNS, Expectation, analyze_video, track

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """25 fps, 20 frames, a texture moving (2, −1) px per frame: 50 px/s right, 25 px/s up."""
    return constant_motion_clip(tmp_path_factory.mktemp("clip") / "c.mp4")


@pytest.mark.parametrize(("method", "deg", "rel"), [("balanced", 0.5, 0.01), ("fast", 2.0, 0.04)])
def test_known_direction_and_speed(clip, method, deg, rel):
    results = list(track(clip, method=method))
    assert len(results) == 19
    true_dir = math.degrees(math.atan2(1, 2))  # right-ccw, dy = −1 is up
    true_speed = math.hypot(2, 1) * 25
    for r in results:
        assert r.dt == pytest.approx(0.04, abs=1e-3)
        assert r.stats.dominant_direction == pytest.approx(true_dir, abs=deg)
        assert r.stats.speed_median == pytest.approx(true_speed, rel=rel)
    assert [r.t for r in results] == pytest.approx([k / 25 for k in range(19)], abs=1e-3)


def test_reference_is_applied(clip):
    r = next(track(clip, method="fast", reference="up-cw"))
    assert r.stats.dominant_direction == pytest.approx(90 - math.degrees(math.atan2(1, 2)), abs=1)


def test_variable_frame_rate_gives_true_speeds(tmp_path):
    # frames 1/20 s and 1/50 s apart in turn; the texture moves 100 px/s, so each
    # pair's displacement follows its own interval
    times = [0.0]
    for k in range(15):
        times.append(times[-1] + (0.05 if k % 2 == 0 else 0.02))
    pos = [(100 * t, 0.0) for t in times]
    path = write_clip(tmp_path / "vfr.mkv", moving_texture((96, 128), pos), times)
    rs = list(track(path, method="fast"))
    dts = [r.dt for r in rs]
    assert dts[:4] == pytest.approx([0.05, 0.02, 0.05, 0.02], abs=1.5e-3)
    for r in rs:
        assert r.stats.speed_median == pytest.approx(100, rel=0.06)  # not 2 px/frame × fps


def test_image_sequence_needs_fps_and_sorts_naturally(tmp_path):
    frames = moving_texture((64, 80), [(k * 1.5, 0) for k in range(12)])
    for k, f in enumerate(frames):  # frame2 must come before frame10
        cv2.imwrite(str(tmp_path / f"frame{k}.png"), np.clip(f, 0, 255).astype(np.uint8))
    with pytest.raises(FlowdirError, match="--fps"):
        video.open_source(tmp_path)
    src = video.open_source(str(tmp_path / "frame*.png"), fps=10)
    ts = [f.t for f in src]
    assert ts == pytest.approx([k / 10 for k in range(12)])
    rs = list(track(tmp_path, fps=10, method="fast"))
    assert all(r.stats.speed_median == pytest.approx(15, rel=0.05) for r in rs)


def test_start_end_tile_without_gaps_or_repeats(clip):
    whole = [(r.t, r.dt) for r in track(clip, method="dis-ultrafast")]
    a = [(r.t, r.dt) for r in track(clip, method="dis-ultrafast", end=0.4)]
    b = [(r.t, r.dt) for r in track(clip, method="dis-ultrafast", start=0.4)]
    assert np.allclose(a + b, whole)
    assert len(a) == 10


def test_step_and_max_frames(clip):
    rs = list(track(clip, method="dis-ultrafast", step=2, max_frames=5))
    assert len(rs) == 4
    assert [r.dt for r in rs] == pytest.approx([0.08] * 4, abs=1e-3)
    assert rs[0].stats.speed_median == pytest.approx(math.hypot(2, 1) * 25, rel=0.05)


def test_scale_halves_displacements_not_speed_units(clip):
    r = next(track(clip, method="fast", scale=0.5))
    # issue 15: speeds stay in the source's pixels whatever the processing scale
    assert r.stats.speed_median == pytest.approx(math.hypot(2, 1) * 25, rel=0.05)


def reversing_clip(path, fps=30.0, seconds=(1.0, 1.0, 1.0), speed=3.0):
    """Right for 1 s, left for 1 s, right again: a direction reversal and a return."""
    pos, x = [], 0.0
    signs = []
    for sign, dur in zip((1, -1, 1), seconds, strict=True):
        signs += [sign] * int(round(dur * fps))
    for s in signs:
        pos.append((x, 0.0))
        x += s * speed
    pos.append((x, 0.0))
    times = [k / fps for k in range(len(pos))]
    return write_clip(path, moving_texture((96, 128), pos, seed=4), times)


def test_alerts_fire_and_clear_with_the_right_timing(tmp_path):
    path = reversing_clip(tmp_path / "rev.mp4")
    e = Expectation(0.0, 45.0, min_duration=0.2, hysteresis=5.0)
    res = analyze_video(path, method="fast", expect=e, camera=None)
    frame_events = [x for x in res.events if x["scope"] == "frame"]
    assert len(frame_events) == 1
    ev = frame_events[0]
    assert ev["start"] == pytest.approx(1.0, abs=1 / 30 + 1e-6)  # the reversal
    assert ev["end"] == pytest.approx(2.0, abs=1 / 30 + 1e-6)  # the return
    assert abs(ev["direction_deg"]) == pytest.approx(180, abs=2)
    # the per-pair alert state is on from confirmation (0.2 s after the start) to the end
    on = [r["t"] for r in res.rows if r["alert"]]
    assert min(on) == pytest.approx(1.2, abs=0.05) and max(on) < 2.25
    assert res.summary["alerts"] == 1


def test_alert_tracker_hysteresis_and_min_duration():
    tr = video.AlertTracker(Expectation(90, 30, min_duration=1.0, hysteresis=10), "frame")
    seq = [
        (0, 90),
        (1, 130),
        (1.5, 95),
        (2, 130),
        (2.5, 130),
        (3.0, 130),
        (3.5, 115),
        (4.0, 115),
        (4.5, 100),
        (5.0, 100),
        (5.5, 100),
        (6.0, float("nan")),
    ]
    states = [tr.update(t, d, 1.0) for t, d in seq]
    # 130 at t=1 is too short (back at 1.5); from 2 it lasts ≥ 1 s → on at 3.0;
    # 115 is inside ±30 but not ±20: stays on; 100 from 4.5 for ≥ 1 s → off at 5.5
    assert states == [False, False, False, False, False, True, True, True, True, True, False, False]
    (ev,) = tr.finish()
    assert (ev.start, ev.end) == (2, 4.5)


def test_expectation_parsing():
    assert Expectation.parse("90±30") == Expectation(90, 30)
    assert Expectation.parse("-45+-10").center == -45
    with pytest.raises(FlowdirError, match="90±30"):
        Expectation.parse("north")
    with pytest.raises(FlowdirError, match="tolerance"):
        Expectation.parse("90±190")


def test_regions_and_grid_rows(clip):
    res = analyze_video(
        clip,
        method="dis-ultrafast",
        regions=[Region.parse("left=0,0,64,96")],
        grid=(1, 2),
        max_frames=3,
    )
    scopes = {r["scope"] for r in res.rows}
    assert scopes == {"frame", "left", "r0c0", "r0c1"}
    assert len(res.rows) == 2 * 4


def test_summary_keys_and_direction_share(clip):
    res = analyze_video(clip, method="fast")
    s = res.summary
    for key in (
        "pairs",
        "duration_s",
        "dominant_direction_deg",
        "speed",
        "coherence",
        "alerts",
        "fps_processed",
    ):
        assert key in s
    assert s["pairs"] == 19 and s["duration_s"] == pytest.approx(19 / 25, abs=1e-3)
    assert s["dominant_direction_deg"] == pytest.approx(math.degrees(math.atan2(1, 2)), abs=1)
    assert s["sectors"]["NE"] == pytest.approx(1.0)  # 26.6° above horizontal is ENE → NE
    assert s["coherence"] == pytest.approx(1, abs=1e-3)


def test_physical_units(clip):
    res = analyze_video(clip, method="fast", m_per_px=0.01, max_frames=4)
    r = res.rows[0]
    assert r["speed_m_s"] == pytest.approx(r["speed"] * 0.01)
    assert r["speed_km_h"] == pytest.approx(r["speed"] * 0.036)


# --- broken inputs ---------------------------------------------------------------


def test_missing_empty_and_garbage_files(tmp_path):
    with pytest.raises(FlowdirError, match="no such file"):
        video.open_source(tmp_path / "none.mp4")
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(FlowdirError, match="empty"):
        video.open_source(tmp_path / "empty.mp4")
    (tmp_path / "junk.mp4").write_bytes(np.random.default_rng(4).bytes(5000))
    with pytest.raises(FlowdirError, match=r"junk\.mp4: not a video"):
        video.open_source(tmp_path / "junk.mp4")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(FlowdirError, match=r"notes\.txt"):
        video.open_source(tmp_path / "notes.txt")


def test_truncated_file_keeps_results_and_reports_where(tmp_path):
    full = constant_motion_clip(tmp_path / "full.mkv", n=40)
    data = full.read_bytes()
    cut = tmp_path / "cut.mkv"
    cut.write_bytes(data[: len(data) * 3 // 4])
    res = analyze_video(cut, method="dis-ultrafast")
    assert 10 < res.summary["pairs"] < 39  # what came before the cut was analysed
    assert res.problem is not None and "cut.mkv" in res.problem
    assert re.search(r"t=\d+\.\d+ s", res.problem)  # says where it broke off
    assert res.summary["problem"] == res.problem


def test_bad_options():
    with pytest.raises(FlowdirError, match="step"):
        video.open_source("x.mp4", step=0)
    with pytest.raises(FlowdirError, match="end"):
        video.open_source("x.mp4", start=2, end=1)
    with pytest.raises(FlowdirError, match="scale"):
        video.open_source("x.mp4", scale=-1)


# --- exports ---------------------------------------------------------------------


def documented_columns() -> list[str]:
    text = (ROOT / "docs" / "video.md").read_text()
    table = text.split("<!-- columns -->")[1]
    return re.findall(r"^\| `(\w+)` \|", table, flags=re.M)


def test_schema_is_documented():
    assert documented_columns() == list(ROW_COLUMNS)


@pytest.mark.parametrize("ext", [".csv", ".jsonl", ".parquet"])
def test_exports_follow_the_schema(clip, tmp_path, ext):
    out = tmp_path / f"rows{ext}"
    ev = tmp_path / "events.csv"
    res = analyze_video(
        clip,
        method="dis-ultrafast",
        out=out,
        events=ev,
        max_frames=6,
        expect=Expectation(180, 20, min_duration=0),
    )
    if ext == ".csv":
        with out.open() as f:
            rows = list(csv.DictReader(f))
        assert list(rows[0].keys()) == list(ROW_COLUMNS)
        assert float(rows[0]["t"]) == pytest.approx(0)
    elif ext == ".jsonl":
        rows = [json.loads(line) for line in out.read_text().splitlines()]
        assert list(rows[0].keys()) == list(ROW_COLUMNS)
    else:
        table = pq.read_table(out)
        assert table.column_names == list(ROW_COLUMNS)
        for name in ROW_COLUMNS:
            want = pa.type_for_alias(ROW_TYPES.get(name, "float64"))
            assert table.schema.field(name).type == want, name
        assert table.schema.metadata[b"flowdir.reference"] == b"right-ccw"
        rows = table.to_pylist()
    assert len(rows) == 5 == res.summary["pairs"]
    with ev.open() as f:
        events = list(csv.DictReader(f))
    assert len(events) == 1 and float(events[0]["start"]) == 0  # 26° is far from 180±20


def test_unknown_output_format(clip, tmp_path):
    with pytest.raises(FlowdirError, match="unknown results format"):
        analyze_video(clip, out=tmp_path / "rows.xlsx", max_frames=3)


def test_annotated_video_and_plot(clip, tmp_path):
    import av

    ann, plot = tmp_path / "a.mp4", tmp_path / "t.png"
    analyze_video(clip, method="dis-ultrafast", annotate=ann, plot=plot, max_frames=6)
    with av.open(str(ann)) as c:
        frames = list(c.decode(video=0))
    assert len(frames) == 5
    assert [f.time for f in frames] == pytest.approx([k / 25 for k in range(5)], abs=2e-3)
    assert plot.read_bytes()[:4] == b"\x89PNG"


# --- the command --------------------------------------------------------------------


def run_cli(*args, **kw):
    return subprocess.run(
        [sys.executable, "-m", "flowdir", *args], capture_output=True, text=True, **kw
    )


def test_cli_json_summary(clip, tmp_path):
    p = run_cli(
        "video",
        str(clip),
        "--method",
        "fast",
        "--json",
        "--out",
        str(tmp_path / "r.csv"),
        "--calibrate",
        "0,0,100,0,1",
    )
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["pairs"] == 19 and s["speed"] == pytest.approx(math.hypot(2, 1) * 25, rel=0.03)
    assert s["speed_m_s"] == pytest.approx(s["speed"] / 100)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["/no/such.mp4"], "no such file"),
        (["{clip}", "--expect", "up"], "90±30"),
        (["{clip}", "--roi", "1,2,3"], "x,y,w,h"),
        (["{clip}", "--grid", "two"], "--grid"),
        (["{clip}", "--calibrate", "1,2"], "--calibrate"),
        (["{clip}", "--method", "magic"], "magic"),
        (["{clip}", "--out", "/no/such/dir/r.csv"], "does not exist"),
    ],
)
def test_cli_errors_are_one_line(clip, args, words):
    p = run_cli("video", *[a.format(clip=clip) for a in args])
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and words in p.stderr, p.stderr


def test_ctrl_c_keeps_what_was_computed(tmp_path):
    frames = moving_texture((240, 320), [(k * 1.0, 0) for k in range(2)])
    seq = tmp_path / "seq"
    seq.mkdir()
    for k in range(400):  # long enough that the run is still going when interrupted
        cv2.imwrite(str(seq / f"f{k:04d}.png"), np.clip(frames[k % 2], 0, 255).astype(np.uint8))
    out = tmp_path / "rows.csv"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "flowdir",
            "video",
            str(seq),
            "--fps",
            "30",
            "--method",
            "balanced",
            "--out",
            str(out),
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 60
    while time.time() < deadline and not list(tmp_path.glob(".rows.csv.*")):
        time.sleep(0.1)
    time.sleep(2.5)  # some pairs are done by then (balanced: ~30 ms a pair here)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    summary = json.loads(stdout)
    assert summary["stopped"] == "interrupted" and summary["pairs"] > 0
    with out.open() as f:
        assert len(list(csv.DictReader(f))) == summary["pairs"]


def test_replay_of_stitched_chunks_equals_one_pass(tmp_path):
    path = reversing_clip(tmp_path / "rev.mp4")
    e = Expectation(0.0, 45.0, min_duration=0.2)
    opts = dict(method="dis-ultrafast", expect=e, camera="affine", smooth=4)
    whole = analyze_video(path, **opts)
    parts = [
        analyze_video(path, start=a, end=b, **opts).rows
        for a, b in ((0, 0.9), (0.9, 1.7), (1.7, None))
    ]
    stitched = []
    for k, rows in enumerate(parts):  # renumber pairs as one pass would
        offset = sum(len(p) for p in parts[:k])
        stitched += [{**r, "pair": r["pair"] + offset} for r in rows]
    rows, events = video.replay(stitched, expect=e, smooth=4)
    assert len(rows) == len(whole.rows)
    for a, b in zip(rows, whole.rows, strict=True):
        assert a["t"] == pytest.approx(b["t"]) and a["alert"] == b["alert"]
        assert (a["direction_smoothed_deg"] is None) == (b["direction_smoothed_deg"] is None)
        if a["direction_smoothed_deg"] is not None:
            assert a["direction_smoothed_deg"] == pytest.approx(b["direction_smoothed_deg"])
    assert events == whole.events


def test_keep_freed_memory_takes_on_glibc() -> None:
    import platform

    from flowdir.video import keep_freed_memory

    # mallopt answers 0 for a value out of its range: both settings must be accepted
    assert keep_freed_memory() is (platform.libc_ver()[0] == "glibc")


def _cells_by_definition(evidence, flow, threshold=2.0, min_area=500.0):
    """The object cells as their rule states it: the components of evidence ∪ (changed
    and moving ≥ 0.5 px), those near (8 cells), over 64 px or under min_area dropped
    back to the evidence."""
    from flowdir.moving import MIN_NOISE

    st, mask = evidence.step, evidence.mask
    h, w = mask.shape
    fx, fy = flow.dx[::st, ::st][:h, :w], flow.dy[::st, ::st][:h, :w]
    changed = evidence.null_residual > threshold * max(evidence.noise, MIN_NOISE)
    wide = mask | (changed & (fx * fx + fy * fy > 0.25))
    n, labels = cv2.connectedComponents(wide.astype(np.uint8), connectivity=8)
    out = mask.copy()
    for i in range(1, n):
        comp = labels == i
        ys, xs = np.nonzero(comp)
        near = any(
            mask[max(0, y - 8) : y + 9, max(0, x - 8) : x + 9].any()
            for y, x in zip(ys, xs, strict=True)
        )
        big = max(np.ptp(ys) + 1, np.ptp(xs) + 1) * st > 64
        if not (near or big or comp.sum() * st * st < min_area):
            out |= comp
    return out


def test_object_cells_follow_their_rule():
    from flowdir.field import FlowField
    from flowdir.moving import MotionEvidence
    from flowdir.video.pipeline import _object_cells

    rng = np.random.default_rng(7)
    for _ in range(60):
        st = int(rng.choice([2, 4]))
        hc, wc = int(rng.integers(8, 60)), int(rng.integers(8, 60))
        shape = (hc * st - int(rng.integers(0, st)), wc * st - int(rng.integers(0, st)))
        flow = FlowField(
            rng.normal(0, rng.uniform(0.2, 1.5), shape), rng.normal(0, rng.uniform(0.2, 1.5), shape)
        )
        null = (rng.random((hc, wc)) * 10).astype(np.float32)
        mask = np.zeros((hc, wc), bool)
        for _ in range(int(rng.integers(0, 3))):
            y, x = rng.integers(0, hc), rng.integers(0, wc)
            mask[y : y + rng.integers(1, 12), x : x + rng.integers(1, 12)] = True
        ev = MotionEvidence(mask, st, float(rng.uniform(1, 4)), 0, 0, 1, 0, null, null)
        min_area = float(rng.choice([16, 100, 500]))
        got = _object_cells(ev, flow, min_area=min_area)
        assert np.array_equal(got, _cells_by_definition(ev, flow, min_area=min_area))


def test_cells_at_full_resolution_repeat_each_cell():
    from flowdir.video.pipeline import _cells_at

    rng = np.random.default_rng(8)
    for st, (hc, wc), shape in [(2, (240, 320), (480, 640)), (2, (241, 321), (481, 641)),
                                (4, (30, 40), (118, 161)), (1, (9, 7), (9, 7))]:  # fmt: skip
        cells = rng.random((hc, wc)) > 0.5
        want = np.zeros(shape, bool)
        ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]]
        inside = (ys // st < hc) & (xs // st < wc)
        want[inside] = cells[ys[inside] // st, xs[inside] // st]
        assert np.array_equal(_cells_at(cells, st, shape), want)
