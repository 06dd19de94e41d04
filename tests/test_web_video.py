"""Video jobs for real: flowdir.analyze_video behind /api/v1/uploads and /api/v1/jobs.

Clips are written by the tests (tests/_clips.py: a texture moving a known number of
pixels per frame at known times) or are the shipped sample clip, whose true motion
its generator wrote into sample.json; expected numbers come from those, with math.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
import warnings

import av
import cv2
import numpy as np
import pytest
from _clips import constant_motion_clip

from flowdir.video import ROW_COLUMNS
from flowdir.web import create_app
from flowdir.web.api_uploads import sample_path, sample_truth
from flowdir.web.jobs import INTERRUPTED, JobStore
from flowdir.web.video_job import analyze_video_runner

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note that it prefers httpx2
    from fastapi.testclient import TestClient

VELOCITY = (2.0, -1.0)  # px per frame, y down: right and up on screen
FPS = 25.0
FRAMES = 20
DIRECTION = math.degrees(math.atan2(-VELOCITY[1], VELOCITY[0]))  # right-ccw: 26.57°
SPEED = math.hypot(*VELOCITY) * FPS  # px/s


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    path = tmp_path_factory.mktemp("clips") / "clip.mp4"
    return constant_motion_clip(path, velocity=VELOCITY, n=FRAMES, fps=FPS)


@pytest.fixture
def client(tmp_path):
    with TestClient(create_app(data_dir=tmp_path / "data")) as c:
        yield c


def wait_done(client, job_id, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        if job["done"]:
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} did not finish: {job}")


def submit(client, *, clip=None, upload=None, name="clip.mp4", **options):
    files = None if clip is None else {"file": (name, clip.read_bytes(), "video/mp4")}
    data = {"options": json.dumps(options)}
    if upload is not None:
        data["upload"] = upload
    r = client.post("/api/v1/jobs", files=files, data=data)
    assert r.status_code == 202, r.text
    return r.json()


def frame_rows(rows, scope="frame"):
    return [r for r in rows if r["scope"] == scope]


def test_a_video_job_end_to_end(client, clip):
    job = submit(client, clip=clip, method="fast", annotate=True, expect="26.57±20")
    assert job["options"] == {"method": "fast", "annotate": True, "expect": "26.57±20"}
    done = wait_done(client, job["id"])
    assert done["state"] == "succeeded" and done["progress"] == 1.0, done
    res = client.get(f"/api/v1/jobs/{job['id']}/results").json()
    s = res["summary"]
    assert s["pairs"] == FRAMES - 1 and s["source"] == "clip.mp4"
    assert s["dominant_direction_deg"] == pytest.approx(DIRECTION, abs=1.5)
    assert s["speed"] == pytest.approx(SPEED, rel=0.05) and s["speed_unit"] == "px/s"
    assert s["coherence"] > 0.99 and s["alerts"] == 0 and res["events"] == []
    rows = frame_rows(res["rows"])
    assert [r["t"] for r in rows] == pytest.approx([k / FPS for k in range(FRAMES - 1)], abs=1e-3)
    assert all(r["dt"] == pytest.approx(1 / FPS, abs=1e-3) for r in rows)
    # the chart's series: what the page plots
    chart = s["timeline"]["frame"]
    assert chart["t"] == [r["t"] for r in rows]
    assert chart["direction_deg"] == pytest.approx([r["direction_deg"] for r in rows])
    # CSV: the same rows, the library's columns
    r = client.get(f"/api/v1/jobs/{job['id']}/results", params={"format": "csv"})
    table = list(csv.DictReader(io.StringIO(r.text)))
    assert len(table) == FRAMES - 1 and set(table[0]) == set(ROW_COLUMNS)
    assert float(table[3]["direction_deg"]) == pytest.approx(rows[3]["direction_deg"])
    # the files: timeline, pictures of one pair, annotated video, moving objects (on by default)
    assert set(res["files"]) == {"timeline.png", "color.png", "arrows.png", "rose.png",
                                 "annotated.mp4", "objects.csv"}  # fmt: skip
    for name, url in res["files"].items():
        r = client.get(url)
        assert r.status_code == 200, name
        if name.endswith(".png"):
            assert r.headers["content-type"] == "image/png"
            assert cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR) is not None
    video = client.get(res["files"]["annotated.mp4"])
    assert video.headers["content-type"] == "video/mp4"
    with av.open(io.BytesIO(video.content)) as c:
        decoded = list(c.decode(video=0))
    assert len(decoded) == FRAMES - 1 and decoded[0].width == 128
    pic = s["pictures"]  # which pair the pictures show: one of the rows
    assert pic["scope"] == "frame" and pic["direction_deg"] == rows[pic["pair"]]["direction_deg"]
    assert client.get(f"/api/v1/jobs/{job['id']}/files/nope.png").status_code == 404
    assert client.get(f"/api/v1/jobs/{job['id']}/files/..%2Fjobs.sqlite3").status_code == 404


def test_stored_upload_preview_region_and_reuse(client, clip):
    r = client.post("/api/v1/uploads", files={"file": ("clip.mp4", clip.read_bytes())})
    assert r.status_code == 201, r.text
    up = r.json()
    assert (up["width"], up["height"], up["frames"]) == (128, 96, FRAMES)
    assert up["fps"] == pytest.approx(FPS, rel=0.02)  # the container's average rate
    assert up["duration_s"] == pytest.approx(FRAMES / FPS, abs=0.05)
    png = client.get(up["preview"])
    img = cv2.imdecode(np.frombuffer(png.content, np.uint8), cv2.IMREAD_COLOR)
    assert png.headers["content-type"] == "image/png" and img.shape == (96, 128, 3)
    assert client.get(f"/api/v1/uploads/{up['id']}").json()["width"] == 128
    # two jobs on one upload, the second with a region of its own
    first = submit(client, upload=up["id"], method="fast")
    second = submit(client, upload=up["id"], method="fast", roi="left=0,0,64,96", smooth=1)
    for job in (first, second):
        assert wait_done(client, job["id"])["state"] == "succeeded"
    res = client.get(f"/api/v1/jobs/{second['id']}/results").json()
    region = res["summary"]["regions"]["left"]
    assert region["dominant_direction_deg"] == pytest.approx(DIRECTION, abs=1.5)
    assert len(frame_rows(res["rows"], "left")) == FRAMES - 1
    assert res["summary"]["pictures"]["scope"] == "left"
    assert res["job"]["filename"] == "clip.mp4"
    # forgetting the upload leaves its jobs whole
    assert client.delete(f"/api/v1/uploads/{up['id']}").json()["deleted"] is True
    r = client.get(f"/api/v1/uploads/{up['id']}")
    assert r.status_code == 404 and r.json()["field"] == "upload"
    r = client.post("/api/v1/jobs", data={"upload": up["id"]})
    assert r.status_code == 404 and r.json()["field"] == "upload"
    assert client.get(f"/api/v1/jobs/{first['id']}/results").status_code == 200


def test_the_sample_clip(client):
    truth = sample_truth()
    vx, vy = truth["velocity_px_per_frame"]
    direction = math.degrees(math.atan2(-vy, vx))  # y down: -vy is up
    info = client.get("/api/v1/uploads/sample").json()
    assert info["truth"] == truth and (info["width"], info["height"]) == (320, 240)
    assert sample_path().stat().st_size < 1_000_000
    job = submit(client, upload="sample", method="fast", expect=f"{direction:.2f}±30")
    assert wait_done(client, job["id"])["state"] == "succeeded"
    res = client.get(f"/api/v1/jobs/{job['id']}/results").json()
    s = res["summary"]
    assert s["pairs"] == truth["frames"] - 1
    assert s["dominant_direction_deg"] == pytest.approx(direction, abs=3)
    # it turns back at reverses_at_s: one alert from then on (min 0.5 s), to the end
    (alert,) = res["events"]
    assert alert["start"] == pytest.approx(truth["reverses_at_s"], abs=0.1)
    assert alert["end"] is None
    assert abs(alert["direction_deg"] - (direction - 180)) < 3
    assert sample_path().exists()  # the job worked on a copy


@pytest.mark.parametrize(
    ("options", "field"),
    [
        ({"method": "nope"}, "options.method"),
        ({"method": "fast", "params": {"levels": 3}}, "options.params"),
        ({"roi": "1,2"}, "options.roi"),
        ({"expect": "north"}, "options.expect"),
        ({"smooth": 0}, "options.smooth"),
        ({"camera": "shaky"}, "options.camera"),
        ({"scale": -1}, "options.scale"),
        ({"annotate": "perhaps"}, "options.annotate"),
        ({"grid": "lots"}, "options.grid"),
        ({"colour": True}, "options.colour"),
    ],
)
def test_bad_options_are_refused_before_a_job_exists(client, options, field):
    r = client.post("/api/v1/jobs", data={"upload": "sample", "options": json.dumps(options)})
    assert r.status_code == 422 and r.json()["field"] == field, r.text
    assert client.get("/api/v1/jobs").json()["jobs"] == []


def test_not_a_video(client, tmp_path):
    junk = b"\x00\x00\x00\x18ftypmp42" + np.random.default_rng(3).bytes(
        4000
    )  # starts like an MP4, is not one
    r = client.post("/api/v1/uploads", files={"file": ("junk.mp4", junk)})
    assert r.status_code == 422 and r.json()["field"] == "file"
    assert "junk.mp4" in r.json()["message"] and "not a video" in r.json()["message"]
    r = client.post("/api/v1/uploads", files={"file": ("a.png", b"\x89PNG....")})
    assert r.status_code == 422 and "is an image" in r.json()["message"]
    # a job on it fails cleanly, naming the client's file, not the server's path
    job = client.post("/api/v1/jobs", files={"file": ("junk.mp4", junk)}).json()
    done = wait_done(client, job["id"])
    assert done["state"] == "failed" and done["error"].startswith("junk.mp4: not a video")
    assert str(tmp_path) not in done["error"]
    r = client.get(f"/api/v1/jobs/{job['id']}/results")
    assert r.status_code == 409 and "not a video" in r.json()["message"]
    assert client.get("/api/v1/uploads/sample").status_code == 200  # the server carries on


def test_cancel_a_running_video_job(tmp_path, clip):
    """The real runner, held at its first pair until the test has cancelled it."""
    cancelled, at_pair = threading.Event(), []

    def held(path, *, progress, **kw):
        def hold(fraction, message=""):
            at_pair.append(message)
            if message.startswith("pair"):
                cancelled.wait(10)
            progress(fraction, message)

        return analyze_video_runner(path, progress=hold, **kw)

    with TestClient(create_app(data_dir=tmp_path / "data", runner=held)) as c:
        job = submit(c, clip=clip, method="fast")
        deadline = time.monotonic() + 10
        while not any(m.startswith("pair") for m in at_pair) and time.monotonic() < deadline:
            time.sleep(0.01)
        r = c.delete(f"/api/v1/jobs/{job['id']}")
        assert r.status_code == 202 and r.json()["deleted"] is False
        cancelled.set()
        done = wait_done(c, job["id"])
        assert done["state"] == "cancelled"
        assert c.get(f"/api/v1/jobs/{job['id']}/results").status_code == 409
    assert sum(m.startswith("pair") for m in at_pair) == 1  # it stopped at the next pair


CRASHING_SERVER = textwrap.dedent(
    """
    import sys, threading, time
    from flowdir.web.jobs import JobManager, JobStore
    from flowdir.web.video_job import analyze_video_runner

    def runner(path, *, progress, cancel, outdir, filename, **options):
        if options.pop("block", False):
            progress(0.4, "working")
            threading.Event().wait()  # until the process is killed
        return analyze_video_runner(
            path, progress=progress, cancel=cancel, outdir=outdir, filename=filename, **options
        )

    store = JobStore(sys.argv[1])
    m = JobManager(store, runner, workers=1)
    m.start()

    def submit(**options):
        p = store.new_upload_path(".mp4"); p.write_bytes(open(sys.argv[2], "rb").read())
        return m.submit(p, filename="clip.mp4", options=options)

    first = submit(method="fast")
    while not store.get(first.id).done:
        time.sleep(0.01)
    blocked = submit(block=True)
    waiting = submit(method="fast")
    while m.get(blocked.id).progress < 0.4:
        time.sleep(0.01)
    print(first.id, blocked.id, waiting.id, store.get(first.id).state, flush=True)
    threading.Event().wait()
    """
)


def test_restart_after_a_crash_with_real_jobs(tmp_path, clip):
    """Kill the server mid-job: the finished job's results and files are still served,
    the interrupted one failed with a reason, the queued one runs after the restart."""
    data = tmp_path / "data"
    proc = subprocess.Popen(
        [sys.executable, "-c", CRASHING_SERVER, str(data), str(clip)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        finished, interrupted, waiting, state = proc.stdout.readline().split()
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    assert state == "succeeded"
    with TestClient(create_app(data_dir=data)) as c:
        res = c.get(f"/api/v1/jobs/{finished}/results").json()
        assert res["summary"]["dominant_direction_deg"] == pytest.approx(DIRECTION, abs=1.5)
        assert c.get(res["files"]["timeline.png"]).status_code == 200
        failed = c.get(f"/api/v1/jobs/{interrupted}").json()
        assert failed["state"] == "failed" and failed["error"] == INTERRUPTED
        later = wait_done(c, waiting)
        assert later["state"] == "succeeded", later
        assert c.get(f"/api/v1/jobs/{waiting}/results").json()["summary"]["pairs"] == FRAMES - 1
    store = JobStore(data)
    try:
        assert {p.name for p in store.files.iterdir()} >= {finished, waiting}
    finally:
        store.close()


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ('{"end": 1e309}', "options.end"),
        ('{"start": Infinity}', "options.start"),
        ('{"alert_after": NaN}', "options.alert_after"),
        ('{"m_per_px": -Infinity}', "options.m_per_px"),
        ('{"roi": "0,0,1e400,8"}', "options.roi"),
        ('{"roi": ["0,0 inf,0 5,5"]}', "options.roi"),
        ('{"expect": {"frame": "1e400±30"}}', "options.expect"),
    ],
)
def test_non_finite_options_are_refused_before_a_job_exists(client, text, field):
    r = client.post("/api/v1/jobs", data={"upload": "sample", "options": text})
    assert r.status_code == 422 and r.json()["field"] == field, r.text
    assert client.get("/api/v1/jobs").json()["jobs"] == []


# --- moving objects and counting lines (issue 12) --------------------------------------


def objects_clip(path):
    """96×128, 16 frames: one rectangle going right at 5 px/frame, across x = 64."""
    from flowdir.objects.synthetic import ObjectScene, SceneObject

    obj = SceneObject(1, "rect", 40, 28, 10, 48, 5.0, 0.0, 11, 80.0)
    return ObjectScene((96, 128), 16, 25.0, (obj,)).write(path)


def test_objects_and_line_counts_in_a_job(client, tmp_path):
    from flowdir.video import AnalysisOptions, analyze_video

    path = objects_clip(tmp_path / "obj.mp4")
    up = client.post("/api/v1/uploads", files={"file": ("obj.mp4", path.read_bytes(), "video/mp4")})
    assert up.status_code == 201, up.text
    upload = up.json()["id"]
    opts = {"method": "dis-ultrafast", "line": ["V=64,0,64,96"], "min_area": 50, "annotate": False}
    job = submit(client, upload=upload, **opts)
    assert wait_done(client, job["id"])["state"] == "succeeded"
    res = client.get(f"/api/v1/jobs/{job['id']}/results").json()
    s = res["summary"]
    one = analyze_video(
        path, AnalysisOptions.parse({k: v for k, v in opts.items() if k != "annotate"})
    )
    assert s["lines"] == one.summary["lines"]
    (line,) = s["lines"]
    assert [c["count"] for c in line["crossings"]] == [1, 0]
    assert len(s["tracks"]) == len(one.summary["tracks"]) >= 1
    crossed = [t for t in s["tracks"] if t["crossed"] == ["V"]]
    assert len(crossed) == 1 and len(crossed[0]["path"]) >= 2 and len(crossed[0]["box"]) == 4
    assert abs(crossed[0]["direction_deg"]) < 20  # going right
    assert "still_s" in s
    # the objects and counts are downloads
    files = res["files"]
    assert {"objects.csv", "counts.csv"} <= set(files)
    rows = list(csv.DictReader(io.StringIO(client.get(files["objects.csv"]).text)))
    assert rows and {int(r["id"]) for r in rows} == {t["id"] for t in s["tracks"]}
    counts = list(csv.DictReader(io.StringIO(client.get(files["counts.csv"]).text)))
    assert sum(int(r["count"]) for r in counts) == 1
    # a line outside the clip's frame is refused at submit, naming it
    r = client.post(
        "/api/v1/jobs",
        data={"upload": upload, "options": json.dumps({"line": ["far=0,0,500,10"]})},
    )
    assert r.status_code == 422 and r.json()["field"] == "options.line", r.text
    assert "far" in r.json()["message"]
    r = client.post("/api/v1/jobs", data={"upload": upload, "options": json.dumps({"line": 7})})
    assert r.status_code == 422 and r.json()["field"] == "options.line", r.text


def test_no_objects_writes_no_objects_file(client, tmp_path):
    path = objects_clip(tmp_path / "obj.mp4")
    job = submit(client, clip=path, method="dis-ultrafast", objects=False, annotate=False)
    assert wait_done(client, job["id"])["state"] == "succeeded"
    res = client.get(f"/api/v1/jobs/{job['id']}/results").json()
    assert "objects.csv" not in res["files"] and "counts.csv" not in res["files"]
    assert res["summary"]["tracks"] == []
