"""Batch: many videos on a Dask cluster equal one process; failures, worker deaths, resume."""

from __future__ import annotations

import csv
import logging
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.dataset as ds
import pytest
from _clips import constant_motion_clip, moving_texture, write_clip

from flowdir import batch
from flowdir._results import ROW_TYPES
from flowdir.field import Region
from flowdir.motion import FlowdirError
from flowdir.video import EVENT_COLUMNS, ROW_COLUMNS, Expectation, analyze_video

distributed = pytest.importorskip("distributed")

EXPECT = Expectation(0.0, 45.0, min_duration=0.2)
# objects off: tracks need one pass, so a video with objects is one chunk (plan.one_pass);
# these tests are about time chunks (objects and lines: the tests at the end)
OPTS = dict(method="dis-ultrafast", expect=EXPECT, smooth=4, objects=False)


@pytest.fixture(scope="module")
def cluster():
    """One LocalCluster for the module: 2 single-threaded worker processes."""
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=logging.ERROR,
    ) as c:
        yield c.scheduler_address


def reversing_clip(path, fps=25.0, seconds=(1.0, 1.0, 1.0), speed=3.0, shape=(96, 128)):
    """Right, left, right again: one alert against 0±45 from 1 s to 2 s."""
    pos, x = [(0.0, 0.0)], 0.0
    for sign, dur in zip((1, -1, 1), seconds, strict=True):
        for _ in range(int(round(dur * fps))):
            x += sign * speed
            pos.append((x, 0.0))
    return write_clip(path, moving_texture(shape, pos, seed=4), [k / fps for k in range(len(pos))])


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    d = tmp_path_factory.mktemp("clips")
    (d / "sub").mkdir()
    return {
        "right": constant_motion_clip(d / "right.mp4", velocity=(2.0, 0.0), n=24),
        "upleft": constant_motion_clip(d / "sub" / "upleft.mkv", velocity=(-1, -1), n=20, seed=2),
        "rev": reversing_clip(d / "rev.mp4"),
    }


def dataset_rows(out, path) -> list[dict]:
    rows = [r for r in batch.read(out, "rows").to_pylist() if r["path"] == str(path)]
    return [{k: r[k] for k in ROW_COLUMNS} for r in rows]


def assert_same_rows(got, want):
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            if isinstance(b[k], float) and not isinstance(b[k], bool):
                assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12), (k, a, b)
            else:
                assert a[k] == b[k], k


def video_of(res, path):
    (s,) = [s for s in res.summaries if s["path"] == str(path)]
    return s


def starts(address, since):
    """(video, chunk) of every chunk task that began computing after ``since``."""
    with distributed.Client(address, set_as_default=False) as c:
        evs = c.get_events(batch.TOPIC)
    return [(m["video"], m["chunk"]) for t, m in evs if t >= since and m.get("start")]


# --- results equal one process ---------------------------------------------------------


def test_rows_equal_single_process(cluster, clips, tmp_path):
    out = tmp_path / "ds"
    res = batch.run(list(clips.values()), out=out, scheduler=cluster, **OPTS)
    assert [s["status"] for s in res.summaries] == ["ok"] * 3
    events = batch.read(out, "events").to_pylist()
    for path in clips.values():
        one = analyze_video(path, **OPTS)
        assert_same_rows(dataset_rows(out, path), one.rows)
        s = video_of(res, path)
        for key in ("pairs", "duration_s", "dominant_direction_deg", "speed", "alerts"):
            assert s[key] == pytest.approx(one.summary[key], rel=1e-9), key
        mine = [{k: e[k] for k in EVENT_COLUMNS} for e in events if e["video"] == s["video"]]
        assert mine == one.events
    assert video_of(res, clips["rev"])["alerts"] == 1  # the events compared are not empty
    # a plain pyarrow dataset over the folder: hive partitions, the documented types
    table = ds.dataset(out / "rows", format="parquet", partitioning="hive").to_table()
    assert sorted(set(table.column("video").to_pylist())) == sorted(res.computed)
    for name in ROW_COLUMNS:
        assert table.schema.field(name).type == pa.type_for_alias(ROW_TYPES.get(name, "float64"))
    assert not list(out.rglob(".*.tmp")) and not (out / "_work").exists()


@pytest.mark.parametrize(
    "extra",
    [
        {},
        {"step": 2},
        {"regions": [Region.parse("left=0,0,64,96")], "grid": (1, 2), "camera": None},
    ],
    ids=["step1", "step2", "regions"],
)
def test_chunks_stitch_to_one_pass(cluster, clips, tmp_path, extra):
    path = clips["rev"]  # 3 s, the alert spans chunk boundaries
    opts = {**OPTS, **extra}
    res = batch.run([path], out=tmp_path / "ds", scheduler=cluster, chunk_seconds=0.4, **opts)
    (s,) = res.summaries
    assert s["status"] == "ok" and s["chunks"] >= 5
    one = analyze_video(path, **opts)
    rows = dataset_rows(tmp_path / "ds", path)
    assert_same_rows(rows, one.rows)
    assert batch.read(tmp_path / "ds", "events").to_pylist() == [
        {"video": s["video"], **e} for e in one.events
    ]
    assert s["alerts"] == one.summary["alerts"] >= 1


# --- faults ------------------------------------------------------------------------------


def test_broken_files_fail_alone(cluster, clips, tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "junk.mp4").write_bytes(np.random.default_rng(2).bytes(4000))
    (bad / "empty.mov").write_bytes(b"")
    full = constant_motion_clip(bad / "full.mkv", n=40)
    data = full.read_bytes()
    (bad / "cut.mkv").write_bytes(data[: len(data) * 3 // 4])
    full.unlink()
    out = tmp_path / "ds"
    res = batch.run([clips["right"], bad], out=out, scheduler=cluster, **OPTS)
    by_name = {Path(s["path"]).name: s for s in res.summaries}
    assert by_name["right.mp4"]["status"] == "ok"
    assert_same_rows(dataset_rows(out, clips["right"]), analyze_video(clips["right"], **OPTS).rows)
    assert "not a video" in by_name["junk.mp4"]["error"]
    assert "empty" in by_name["empty.mov"]["error"]
    cut = by_name["cut.mkv"]  # breaks off: the pairs before the cut are kept, and why it stopped
    assert cut["status"] == "error" and "before its stated duration" in cut["error"]
    assert 10 < cut["pairs"] < 39 and len(dataset_rows(out, bad / "cut.mkv")) == cut["pairs"]
    assert {s["path"] for s in res.failed} == {
        str(bad / n) for n in ("junk.mp4", "empty.mov", "cut.mkv")
    }
    table = batch.read(out, "summary")
    assert table.num_rows == 4 and table.schema.field("status").type == pa.string()


def test_killed_worker_costs_only_a_retry(cluster, tmp_path):
    path = reversing_clip(tmp_path / "big.mp4", seconds=(1.2, 1.2, 1.2), shape=(240, 320))
    opts = dict(method="dis-medium", expect=EXPECT, objects=False)
    out = tmp_path / "ds"
    box: dict = {}
    since = time.time()
    t = threading.Thread(
        target=lambda: box.update(
            res=batch.run([path], out=out, scheduler=cluster, chunk_seconds=0.6, **opts)
        )
    )
    t.start()
    with distributed.Client(cluster, set_as_default=False) as c:
        pids = set(c.run(os.getpid).values())  # only our cluster's worker processes
        victim = None
        deadline = time.time() + 60
        while victim is None and time.time() < deadline:
            for ts, m in c.get_events(batch.TOPIC):
                if ts >= since and m.get("start") and m["pid"] in pids:
                    done = list(out.glob(f"_work/*/*/chunk-{m['chunk']:05d}.parquet"))
                    if not done:
                        victim = m
                        break
            time.sleep(0.02)
        assert victim is not None, "no chunk task was seen running"
        os.kill(victim["pid"], signal.SIGKILL)
    t.join(timeout=120)
    res = box["res"]
    (s,) = res.summaries
    assert s["status"] == "ok", s["error"]
    # the killed task ran again, elsewhere; every pair is there exactly once
    again = starts(cluster, since).count((victim["video"], victim["chunk"]))
    assert again >= 2
    rows = dataset_rows(out, path)
    n_frames = 1 + 3 * round(1.2 * 25)
    assert [r["pair"] for r in rows] == list(range(n_frames - 1))
    assert_same_rows(rows, analyze_video(path, **opts).rows)


# --- resume ------------------------------------------------------------------------------


def test_resume_computes_only_the_remainder(cluster, clips, tmp_path):
    out = tmp_path / "ds"
    first = batch.run([clips["right"], clips["upleft"]], out=out, scheduler=cluster, **OPTS)
    ids = {Path(s["path"]).stem: s["video"] for s in first.summaries}
    stamps = {
        v: os.stat(out / "rows" / f"video={v}" / "part-0.parquet").st_mtime_ns for v in ids.values()
    }
    since = time.time()
    res = batch.run(list(clips.values()), out=out, scheduler=cluster, **OPTS)
    assert sorted(res.skipped) == sorted(ids.values())
    rev = video_of(res, clips["rev"])["video"]
    assert res.computed == [rev]
    assert {v for v, _ in starts(cluster, since)} == {rev}  # the tasks that actually ran
    for v, ns in stamps.items():  # finished files were not touched
        assert os.stat(out / "rows" / f"video={v}" / "part-0.parquet").st_mtime_ns == ns
    # a crash between a video's rows and its summary: only that video is redone
    os.unlink(out / "summary" / f"video={ids['upleft']}" / "part-0.parquet")
    res = batch.run(list(clips.values()), out=out, scheduler=cluster, **OPTS)
    assert res.computed == [ids["upleft"]]
    table = batch.read(out, "rows").to_pylist()
    keys = [(r["video"], r["pair"], r["scope"]) for r in table]
    assert len(keys) == len(set(keys)) == sum(s["pairs"] for s in res.summaries)
    # other options are other results: everything is redone, nothing duplicated
    res = batch.run(list(clips.values()), out=out, scheduler=cluster, **{**OPTS, "smooth": 2})
    assert len(res.computed) == 3 and batch.read(out, "rows").num_rows == len(keys)


def _long_clip(tmp_path):
    """12 s (40 chunks of 0.3 s): long enough that an interrupt at the first finished
    chunk comes before the last one, however fast the machine (the 3 s clip's ten
    chunks could all be done, and the video finished, before the interrupt)."""
    return reversing_clip(tmp_path / "long.mp4", seconds=(4.0, 4.0, 4.0))


def test_interrupted_run_reuses_finished_chunks(cluster, tmp_path):
    out = tmp_path / "ds"
    path = _long_clip(tmp_path)

    def stop_after_first_chunk(p):
        if list(out.glob("_work/*/*/chunk-*.parquet")):
            raise KeyboardInterrupt  # what Ctrl-C does in the middle of a run

    kw = dict(out=out, scheduler=cluster, chunk_seconds=0.3, **OPTS)
    with pytest.raises(KeyboardInterrupt):
        batch.run([path], progress=stop_after_first_chunk, **kw)
    assert not list((out / "summary").glob("*"))  # nothing looks complete
    res = batch.run([path], **kw)
    (s,) = res.summaries
    assert res.chunks_reused >= 1 and res.chunks_run + res.chunks_reused == s["chunks"]
    assert_same_rows(dataset_rows(out, path), analyze_video(path, **OPTS).rows)


def test_a_changed_file_replaces_its_old_results(cluster, tmp_path):
    clip = constant_motion_clip(tmp_path / "v.mp4", n=12)
    out = tmp_path / "ds"
    old = batch.run([clip], out=out, scheduler=cluster, **OPTS).summaries[0]["video"]
    constant_motion_clip(clip, n=16, velocity=(0.0, 2.0))
    os.utime(clip, ns=(time.time_ns(), time.time_ns() + 10**9))
    (s,) = batch.run([clip], out=out, scheduler=cluster, **OPTS).summaries
    assert s["video"] != old and s["pairs"] == 15
    assert batch.read(out, "summary").column("video").to_pylist() == [s["video"]]
    assert batch.read(out, "rows").num_rows == 15


# --- inputs ------------------------------------------------------------------------------


def test_video_ids_are_stable_unique_and_path_safe(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    x = constant_motion_clip(tmp_path / "a" / "cam 1.mp4", n=3)
    y = constant_motion_clip(tmp_path / "b" / "cam 1.mp4", n=3)
    assert (
        batch.video_id(x) == batch.video_id(str(x)) == batch.video_id(tmp_path / "b/../a/cam 1.mp4")
    )
    assert batch.video_id(x) != batch.video_id(y)
    assert re.fullmatch(r"cam_1-[0-9a-f]{12}", batch.video_id(x))
    before = batch.video_id(x)
    os.utime(x, ns=(0, 10**9))
    assert batch.video_id(x) != before


def test_find_inputs(tmp_path):
    (tmp_path / "a" / "deep").mkdir(parents=True)
    (tmp_path / "seq").mkdir()
    for name in ("a/one.mp4", "a/deep/two.MKV", "a/.hidden.mp4", "a/notes.txt"):
        (tmp_path / name).write_bytes(b"x")
    cv2.imwrite(str(tmp_path / "seq" / "f0.png"), np.zeros((8, 8), np.uint8))
    found = [p for p, _ in batch.find_inputs([tmp_path / "a"])]
    assert found == [str(tmp_path / "a/one.mp4"), str(tmp_path / "a/deep/two.MKV")]
    found = batch.find_inputs([str(tmp_path / "**" / "*.mp4"), tmp_path / "seq"], fps=5)
    assert found == [(str(tmp_path / "a/one.mp4"), {}), (str(tmp_path / "seq"), {"fps": 5})]
    with pytest.raises(FlowdirError, match="no such file"):
        batch.find_inputs([tmp_path / "nope.mp4"])
    with pytest.raises(FlowdirError, match="give --fps"):
        batch.find_inputs([tmp_path / "seq"])
    with pytest.raises(FlowdirError, match="matches no videos"):
        batch.find_inputs([str(tmp_path / "*.avi")])


def test_manifest_gives_per_video_options(cluster, clips, tmp_path):
    seq = tmp_path / "frames"
    seq.mkdir()
    for k, f in enumerate(moving_texture((64, 80), [(1.5 * k, 0) for k in range(10)])):
        cv2.imwrite(str(seq / f"f{k}.png"), np.clip(f, 0, 255).astype(np.uint8))
    rel = os.path.relpath(clips["rev"], tmp_path)
    manifest = tmp_path / "list.csv"
    with manifest.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["path", "fps", "start", "end", "roi", "expect", "m_per_px"])
        w.writerow(["frames", "10", "", "", "", "", ""])
        w.writerow([rel, "", "0.5", "2.5", "left=0,0,64,96|64,0,64,96", "frame:0±45", "0.01"])
    out = tmp_path / "ds"
    res = batch.run([manifest], out=out, scheduler=cluster, method="dis-ultrafast")
    assert [s["status"] for s in res.summaries] == ["ok", "ok"]
    want = analyze_video(seq, fps=10, method="dis-ultrafast")
    assert_same_rows(dataset_rows(out, seq), want.rows)
    regions = [Region.parse("left=0,0,64,96"), Region("roi2", (64, 0, 64, 96))]
    e = {"frame": Expectation(0, 45)}
    opts = dict(start=0.5, end=2.5, regions=regions, expect=e, m_per_px=0.01)
    want = analyze_video(clips["rev"], method="dis-ultrafast", **opts)
    got = dataset_rows(out, clips["rev"])
    assert_same_rows(got, want.rows)
    assert {r["scope"] for r in got} == {"frame", "left", "roi2"}
    assert got[0]["t"] == pytest.approx(0.52) and got[0]["speed_m_s"] is not None
    s = video_of(res, clips["rev"])
    assert s["alerts"] == len(want.events) >= 1
    assert s["speed_m_s"] == pytest.approx(s["speed"] * 0.01)


@pytest.mark.parametrize(
    ("header", "row", "words"),
    [
        (["file"], ["x.mp4"], "needs a 'path' column"),
        (["path", "colour"], ["x.mp4", "red"], "unknown manifest column"),
        (["path", "fps"], ["x.mp4", "fast"], ":2: column fps"),
        (["path", "roi"], ["x.mp4", "1,2,3"], ":2: region"),
        (["path"], [""], ":2: the path is empty"),
    ],
)
def test_bad_manifests(tmp_path, header, row, words):
    m = tmp_path / "m.csv"
    with m.open("w", newline="") as f:
        csv.writer(f).writerows([header, row])
    with pytest.raises(FlowdirError, match=re.escape(words)):
        batch.find_inputs([m])


# --- the command -------------------------------------------------------------------------


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "flowdir", "batch", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["/no/such.mp4"], "no such file"),
        (["{clip}", "--chunk-seconds", "0"], "chunk_seconds"),
        (["{clip}", "--expect", "up"], "90±30"),
        (["{clip}", "--method", "magic"], "magic"),
        (["{clip}", "--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "--workers"),
        (["{clip}", "--roi", "1,2,3"], "x,y,w,h"),
    ],
)
def test_cli_errors_are_one_line(clips, tmp_path, args, words):
    p = run_cli(*[a.format(clip=clips["right"]) for a in args], "--out", tmp_path / "ds")
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and words in p.stderr, p.stderr


def test_cli_summary_and_exit_codes(cluster, clips, tmp_path):
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(np.random.default_rng(1).bytes(3000))  # the same junk every run
    out = tmp_path / "ds"
    args = ["--out", out, "--scheduler", cluster, "--method", "dis-ultrafast", "--expect", "0±45"]
    p = run_cli(clips["right"], clips["rev"], *args)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert len(lines) == 3 and all(" ok " in line for line in lines[:2])
    assert re.search(r"2 videos: 2 analysed now, 0 already done, 0 failed", lines[-1])
    assert "1 alert" in lines[1]
    p = run_cli(clips["right"], clips["rev"], junk, *args)
    assert p.returncode == 1, p.stderr
    assert "2 already done, 1 failed" in p.stdout, p.stdout
    assert "junk.mp4: not a video" in p.stdout, p.stdout


def test_cli_default_local_cluster(clips, tmp_path):
    args = ["--out", tmp_path / "ds", "--workers", "1", "--method", "dis-ultrafast"]
    p = run_cli(clips["upleft"], *args)
    assert p.returncode == 0, p.stderr
    assert "dashboard http" in p.stderr
    assert "1 videos" not in p.stdout and "1 video: 1 analysed now" in p.stdout
    assert batch.read(tmp_path / "ds", "summary").column("pairs").to_pylist() == [19]


def test_results_do_not_depend_on_what_a_worker_did_before():
    # workers are long-lived and estimators keep instances between calls: a small
    # frame in between (DIS adapts its scales to it) must not change a large one's flow
    from flowdir import estimate

    big = [np.uint8(f) for f in moving_texture((96, 128), [(0, 0), (2, 1)])]
    small = [np.uint8(f) for f in moving_texture((40, 48), [(0, 0), (1, 0)], seed=3)]
    first = estimate(*big, method="dis-ultrafast")
    estimate(*small, method="dis-ultrafast")
    again = estimate(*big, method="dis-ultrafast")
    assert np.array_equal(first.dx, again.dx) and np.array_equal(first.dy, again.dy)


def documented(table: str) -> list[str]:
    text = (Path(__file__).resolve().parents[1] / "docs" / "batch.md").read_text()
    part = text.split(f"<!-- {table} -->")[1].split(f"<!-- /{table} -->")[0]
    return re.findall(r"^\| `(\w+)` \|", part, flags=re.M)


def test_tables_are_documented():
    assert documented("summary") == list(batch.SUMMARY_COLUMNS)
    assert documented("manifest") == list(batch.MANIFEST_COLUMNS)


def test_cli_ctrl_c_then_resume(cluster, tmp_path):
    path = reversing_clip(tmp_path / "v.mp4", shape=(240, 320))
    out = tmp_path / "ds"
    args = [
        "--out",
        out,
        "--scheduler",
        cluster,
        "--method",
        "dis-medium",
        "--chunk-seconds",
        "0.3",
        "--no-objects",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "flowdir", "batch", str(path), *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 60
    while time.time() < deadline and not list(out.glob("_work/*/*/chunk-*.parquet")):
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "run the same command to resume" in stderr
    assert not list((out / "summary").glob("*"))
    res = batch.run(
        [path], out=out, scheduler=cluster, method="dis-medium", chunk_seconds=0.3, objects=False
    )
    assert res.chunks_reused >= 1 and res.summaries[0]["status"] == "ok"
    assert [r["pair"] for r in dataset_rows(out, path)] == list(range(75))


# --- issue 15: hardening -----------------------------------------------------------------


def _hold_lock(out):
    """A process that holds OUT's lock (as a running batch does) until killed."""
    code = (
        "import fcntl, json, os, socket, sys, time\n"
        "f = open(sys.argv[1] + '/.flowdir-batch.lock', 'a+')\n"
        "fcntl.flock(f, fcntl.LOCK_EX)\n"
        "f.truncate(0); f.write(json.dumps({'pid': os.getpid(), 'host': socket.gethostname(),"
        " 'started': '2024-01-02T03:04:05+00:00'})); f.flush()\n"
        "print('locked', flush=True); time.sleep(120)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "locked"
    return p


def test_a_second_run_on_the_same_out_is_refused(clips, tmp_path):
    out = tmp_path / "ds"
    out.mkdir()
    holder = _hold_lock(out)
    try:
        with pytest.raises(FlowdirError, match="in use by another flowdir batch run") as e:
            batch.run([clips["right"]], out=out, **OPTS)
        assert str(out) in str(e.value) and f"pid {holder.pid}" in str(e.value)
        assert "since 2024-01-02T03:04:05" in str(e.value)
        p = run_cli(clips["right"], "--out", out, "--workers", "1")  # the command: one line, 2
        assert p.returncode == 2, p.stderr
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and str(out) in lines[0] and f"pid {holder.pid}" in lines[0]
    finally:
        holder.kill()
        holder.wait()
    assert not (out / "summary").exists()  # nothing was touched


def test_a_stale_lock_is_taken_over(tmp_path):
    from flowdir.batch import runner

    out = tmp_path / "ds"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # a pid that no longer runs
    import socket

    (out / runner.LOCK_NAME).write_text(
        f'{{"pid": {dead.pid}, "host": "{socket.gethostname()}", "started": "2024-01-01T00:00"}}'
    )
    said = []
    with runner._locked(out, said.append) as me:
        assert me["pid"] == os.getpid()
        assert f'"pid": {os.getpid()}' in (out / runner.LOCK_NAME).read_text()
    assert len(said) == 1 and "took over the stale lock" in said[0] and str(dead.pid) in said[0]
    with runner._locked(out, said.append):  # a clean end leaves no record: quiet next time
        pass
    assert len(said) == 1
    # where flock may not be honoured (a network file system) the record still guards
    (out / runner.LOCK_NAME).write_text('{"pid": 1, "host": "elsewhere.example", "started": "x"}')
    with pytest.raises(FlowdirError, match=r"another host .*elsewhere\.example"):
        with runner._locked(out, said.append):
            pass


def _finished_video(clip, out, opts=OPTS):
    """One video run by calling its tasks directly (no cluster): (job, workdir, chunk metas)."""
    from flowdir.batch import plan, store, tasks

    job = plan.Job.make(str(clip), dict(opts))
    probe = tasks._probe(job)
    p = plan._plan(job, probe, 0.3)
    work = str(store._workdir(out, job, p))
    metas = [tasks._chunk_task(job, k, a, b, work, str(out)) for k, (a, b) in enumerate(p)]
    return job, work, metas


def test_finishing_a_video_is_idempotent(clips, tmp_path, monkeypatch):
    from flowdir.batch import runner, tasks

    out = tmp_path / "ds"
    job, work, metas = _finished_video(clips["right"], out)
    assert len(metas) >= 2
    other = out / "_work" / job.video / "another-plan"  # another run's chunks (another plan)
    other.mkdir(parents=True)
    (other / "chunk-00000.parquet").write_bytes(b"theirs")
    first = tasks._finish_task(job, work, str(out), *metas)
    assert first["status"] == "ok"
    assert (other / "chunk-00000.parquet").read_bytes() == b"theirs"  # never deleted
    files = sorted(out.glob("*/video=*/part-0.parquet"))
    stamps = [f.stat().st_mtime_ns for f in files]
    # the same finish task again (Dask ran it twice): the ok result is left intact
    assert tasks._finish_task(job, work, str(out), *metas)["status"] == "ok"
    # a twin that checked before the other finished, then found the chunks gone
    real = tasks._done
    calls = []

    def late(out_, job_):
        calls.append(1)
        return None if len(calls) == 1 else real(out_, job_)

    monkeypatch.setattr(tasks, "_done", late)
    again = tasks._finish_task(job, work, str(out), *metas)
    assert again["status"] == "ok" and again["fingerprint"] == job.fingerprint
    monkeypatch.setattr(tasks, "_done", real)
    # the runner's error record (a finish task that failed, a probe) does not replace it
    assert runner._fail(out, job, "x: the task failed (KilledWorker)")["status"] == "ok"
    assert [f.stat().st_mtime_ns for f in files] == stamps
    (s,) = batch.read(out, "summary").to_pylist()
    assert s["status"] == "ok" and s["error"] is None
    assert not list(out.rglob(".*.tmp"))


def test_error_rows_are_null_and_files_carry_metadata(cluster, clips, tmp_path):
    import pyarrow.parquet as pq

    junk = tmp_path / "junk.mp4"
    junk.write_bytes(np.random.default_rng(3).bytes(3000))
    out = tmp_path / "ds"
    seen = []
    res = batch.run(
        [clips["right"], junk], out=out, scheduler=cluster, progress=seen.append, **OPTS
    )
    ok, bad = res.summaries
    assert ok["status"] == "ok" and bad["status"] == "error"
    (row,) = [r for r in batch.read(out, "summary").to_pylist() if r["status"] == "error"]
    stats = ["duration_s", "dominant_direction_deg", "compass", "coherence", "speed"]
    stats += ["speed_p90", "moving_share", "alerts", "speed_m_s", "speed_km_h"]
    stats += [f"sector_{s}" for s in ("N", "NE", "E", "SE", "S", "SW", "W", "NW")]
    for summary in (bad, row):
        assert {k: summary[k] for k in stats} == dict.fromkeys(stats), summary
        assert summary["pairs"] == 0
    # an average over the dataset is the ok video's, not halved by the junk
    speeds = batch.read(out, "summary").column("speed")
    assert pa.compute.mean(speeds).as_py() == pytest.approx(ok["speed"])
    for table in ("rows", "events", "summary"):
        meta = pq.read_schema(out / table / f"video={ok['video']}" / "part-0.parquet").metadata
        assert meta[b"flowdir.reference"] == b"right-ccw"
        assert meta[b"flowdir.source"] == str(clips["right"]).encode()
        assert meta[b"flowdir.method"] == b"dis-ultrafast"
        assert meta[b"flowdir.speed_unit"] == b"px/s"
    meta = pq.read_schema(out / "summary" / f"video={bad['video']}" / "part-0.parquet").metadata
    assert meta[b"flowdir.source"] == str(junk).encode()
    # the progress counts the readable videos only
    assert seen and {p.videos_total for p in seen} == {1} and seen[-1].videos_done == 1


def test_summary_line_counts_reused_chunks_as_reused(cluster, tmp_path):
    out = tmp_path / "ds"
    path = _long_clip(tmp_path)

    def stop_after_first_chunk(p):
        if list(out.glob("_work/*/*/chunk-*.parquet")):
            raise KeyboardInterrupt

    kw = dict(out=out, scheduler=cluster, chunk_seconds=0.3, **OPTS)
    with pytest.raises(KeyboardInterrupt):
        batch.run([path], progress=stop_after_first_chunk, **kw)
    # the workers may finish every chunk before the interrupt reaches them (a fast
    # machine), and a task already running finishes its chunk after it: once no chunk
    # has been written for a while, keep the first one only, as if the run had stopped
    # right after it
    done, deadline = [], time.time() + 20
    while time.time() < deadline:
        now = sorted(out.glob("_work/*/*/chunk-*.parquet"))
        if now and now == done:
            break
        done = now
        time.sleep(0.5)
    assert done
    for extra in done[1:]:
        extra.unlink()
    res = batch.run([path], **kw)
    (s,) = res.summaries
    assert res.resumed == [s["video"]]
    assert 0 < res.pairs_reused < s["pairs"] and res.pairs == s["pairs"] - res.pairs_reused
    from flowdir.cli.batch import _print_batch

    lines = []
    import click

    orig = click.echo
    try:
        click.echo = lambda msg="", **k: lines.append(msg)
        _print_batch(res)
    finally:
        click.echo = orig
    last = lines[-1]
    assert "1 video: 0 analysed now, 1 resumed" in last, last
    assert res.chunks_reused == 1  # the one chunk kept above
    assert "(1 chunk reused)" in last and f"{res.pairs} pairs" in last, last


def test_cli_ctrl_c_on_a_local_cluster_prints_one_line(tmp_path):
    path = reversing_clip(tmp_path / "v.mp4", shape=(240, 320))
    out = tmp_path / "ds"
    args = ["--out", out, "--workers", "2", "--method", "dis-medium", "--chunk-seconds", "0.3"]
    args.append("--no-objects")  # a video with objects is one chunk
    proc = subprocess.Popen(
        [sys.executable, "-m", "flowdir", "batch", str(path), *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group: Ctrl-C in a terminal reaches all of it
    )
    deadline = time.time() + 90
    while time.time() < deadline and not list(out.glob("_work/*/*/chunk-*.parquet")):
        time.sleep(0.02)
    time.sleep(0.3)  # tasks are running on both workers
    os.killpg(proc.pid, signal.SIGINT)  # what the terminal does: the command and its workers
    _, stderr = proc.communicate(timeout=90)
    assert proc.returncode == 130, stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    lines = [line for line in lines if "Dask dashboard" not in line]
    assert len(lines) <= 1, stderr  # with the dashboard line: ≤ 2
    assert "interrupted" in lines[0] and "run the same command to resume" in lines[0]


@pytest.mark.parametrize(
    ("header", "row", "words"),
    [
        (["path", "start"], ["x.mp4", "inf"], ":2: column start must be a finite number"),
        (["path", "end"], ["x.mp4", "1e400"], ":2: column end must be a finite number"),
        (["path", "roi"], ["x.mp4", "0,0 1e400,0 5,5"], ":2: column roi"),
    ],
)
def test_manifest_cells_must_be_finite(tmp_path, header, row, words):
    m = tmp_path / "m.csv"
    with m.open("w", newline="") as f:
        csv.writer(f).writerows([header, row])
    with pytest.raises(FlowdirError, match=re.escape(f"{m}{words}")):
        batch.find_inputs([m])


# --- objects and counting lines (issue 12) -----------------------------------------------


def objects_clip(path):
    """A 96×128 clip of 16 frames: one textured 40×28 rectangle going right at 5 px/frame
    (125 px/s), crossing x = 64 at about frame 11. (A 24×16 one is smaller than DIS
    ultrafast's 32 px patches: its flow is a third of the motion, and the frames do not
    confirm it as moving.)"""
    from flowdir.objects.synthetic import ObjectScene, SceneObject

    obj = SceneObject(1, "rect", 40, 28, 10, 48, 5.0, 0.0, 11, 80.0)
    return ObjectScene((96, 128), 16, 25.0, (obj,)).write(path)


LINE = "V=64,0,64,96"
OBJ_OPTS = dict(method="dis-ultrafast", min_area=50.0)


def test_objects_and_counts_tables_equal_one_pass(cluster, tmp_path):
    import json

    import pyarrow.parquet as pq

    from flowdir.video import AnalysisOptions
    from flowdir.video.pipeline import COUNT_COLUMNS, OBJECT_COLUMNS

    clip = objects_clip(tmp_path / "obj.mp4")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(np.random.default_rng(5).bytes(2000))
    manifest = tmp_path / "list.csv"  # the line and min_speed as manifest cells
    manifest.write_text(f'path,line,min_speed\n{clip.name},"{LINE}",1\n')
    out = tmp_path / "ds"
    res = batch.run([manifest, junk], out=out, scheduler=cluster, chunk_seconds=0.2, **OBJ_OPTS)
    s, bad = res.summaries
    assert s["status"] == "ok" and bad["status"] == "error"
    assert s["chunks"] == 1 and res.one_pass == [s["video"]]  # tracks need one pass
    o = AnalysisOptions.parse({**OBJ_OPTS, "line": [LINE], "min_speed": 1})
    one = analyze_video(
        clip, o, objects_out=tmp_path / "o.parquet", counts_out=tmp_path / "c.parquet"
    )
    want_obj = pq.read_table(tmp_path / "o.parquet").to_pylist()
    want_cnt = pq.read_table(tmp_path / "c.parquet").to_pylist()
    assert want_obj and sum(r["count"] for r in want_cnt) == 1  # not an empty comparison
    got = batch.read(out, "objects").to_pylist()
    assert {r["video"] for r in got} == {s["video"]}
    assert [{k: r[k] for k in OBJECT_COLUMNS} for r in got] == want_obj
    assert {r["path"] for r in got} == {str(clip)}
    got = batch.read(out, "counts").to_pylist()
    assert [{k: r[k] for k in COUNT_COLUMNS} for r in got] == want_cnt
    # the summary: line counts (JSON text), tracks, crossings and still time
    lines = json.loads(s["lines"])
    assert [(ln["name"], [c["count"] for c in ln["crossings"]]) for ln in lines] == [
        (ln["name"], [c["count"] for c in ln["crossings"]]) for ln in one.summary["lines"]
    ]
    assert lines[0]["crossings"][0]["flux_px2_s"] > 0
    assert s["crossings"] == 1 and s["tracks"] == len(one.summary["tracks"]) >= 1
    assert s["still_s"] == pytest.approx(one.summary["still_s"])
    (row,) = [r for r in batch.read(out, "summary").to_pylist() if r["video"] == s["video"]]
    assert json.loads(row["lines"]) == lines and row["tracks"] == s["tracks"]
    # the failed video: null, and no objects or counts of its own
    for k in ("still_s", "tracks", "crossings", "lines"):
        assert bad[k] is None, k
    assert not (out / "objects" / f"video={bad['video']}").exists()
    for table in ("objects", "counts"):
        meta = pq.read_schema(out / table / f"video={s['video']}" / "part-0.parquet").metadata
        assert meta[b"flowdir.source"] == str(clip).encode()
        assert meta[b"flowdir.video"] == s["video"].encode()
        assert meta[b"flowdir.method"] == b"dis-ultrafast"
    # objects off and no line: other options (a new fingerprint), chunks again, and the
    # old objects and counts are gone
    res = batch.run([clip], out=out, scheduler=cluster, chunk_seconds=0.2, objects=False,
                    **OBJ_OPTS)  # fmt: skip
    (s2,) = res.summaries
    assert s2["status"] == "ok" and s2["chunks"] >= 2 and res.one_pass == []
    assert s2["tracks"] is None and s2["lines"] is None and s2["still_s"] is not None
    assert not (out / "objects" / f"video={s2['video']}").exists()
    assert not (out / "counts" / f"video={s2['video']}").exists()


def test_cli_batch_has_the_object_options(tmp_path):
    from click.testing import CliRunner

    from flowdir.cli import cli

    text = CliRunner().invoke(cli, ["batch", "--help"]).output
    for flag in ("--line", "--min-area", "--min-speed", "--noise-floor", "--no-objects"):
        assert flag in text, flag
    res = CliRunner().invoke(
        cli, ["batch", str(tmp_path / "x.mp4"), "--out", str(tmp_path / "o"), "--line", "V=1,2"]
    )
    assert res.exit_code != 0 and "--line" in (res.output + str(res.exception))
