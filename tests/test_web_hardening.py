"""The web app against hostile or careless clients (issue 15, "Hardening from outside testing").

Non-finite numbers, bad stored rows, options the video rules out, error bodies that
name their field, the OpenAPI schema's error answers, ReDoc loading nothing from
outside, job time limits, re-runs, and a real ``flowdir serve`` stopped by SIGTERM.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from flowdir.web import create_app
from flowdir.web.jobs import JobManager, JobResult, JobStore

pytestmark = pytest.mark.timeout(120)


def quick(path, *, progress, cancel, outdir, filename, **options):
    progress(1.0, "done")
    return JobResult({"n": 1}, [{"i": 1}], [])


def watching(path, *, progress, cancel, **_):
    cancel.wait(30)
    return JobResult({}, [], [])


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    """The app with the real video runner (nothing here lets a job run far)."""
    app = create_app(data_dir=tmp_path_factory.mktemp("data"))
    with TestClient(app) as c:
        yield c


def job(client, options, **form):
    return client.post(
        "/api/v1/jobs",
        data={"upload": "sample", "options": options, **form},
    )


# --- non-finite numbers ---------------------------------------------------------------


@pytest.mark.parametrize("name", ["end", "start", "alert_after", "hysteresis", "m_per_px",
                                  "noise_floor"])  # fmt: skip
@pytest.mark.parametrize("value", ["Infinity", "-Infinity", "NaN", "1e309"])
def test_non_finite_options_are_422_before_any_job_exists(video, name, value):
    before = len(video.get("/api/v1/jobs").json()["jobs"])
    r = job(video, f'{{"{name}": {value}}}')
    assert r.status_code == 422, r.text
    assert r.json()["field"] == f"options.{name}"
    after = video.get("/api/v1/jobs")
    assert after.status_code == 200 and len(after.json()["jobs"]) == before


@pytest.mark.parametrize("options, field", [
    ('{"roi": "inf,0,10,10"}', "options.roi"),
    ('{"roi": "1e400,0,10,10"}', "options.roi"),
    ('{"roi": ["a=0,0,10,10", "b=1e400,0,10,10"]}', "options.roi"),
    ('{"params": {"levels": NaN}}', "options.params"),
])  # fmt: skip
def test_non_finite_numbers_anywhere_in_options(video, options, field):
    r = job(video, options)
    assert r.status_code == 422, r.text
    assert r.json()["field"] == field


def test_non_finite_roi_on_flow(video):
    png = _png(16, 16)
    r = video.post(
        "/api/v1/flow",
        files={"frame0": ("a.png", png), "frame1": ("b.png", png)},
        data={"roi": "1e400,0,4,4"},
    )
    assert r.status_code == 422 and r.json()["field"] == "roi", r.text


def test_a_bad_stored_row_does_not_hide_the_others(tmp_path):
    app = create_app(data_dir=tmp_path, runner=quick)
    with TestClient(app) as c:
        good = c.post("/api/v1/jobs", files={"file": ("a.mp4", b"0123")}).json()["id"]
        db = sqlite3.connect(tmp_path / "jobs.sqlite3")
        now = time.time()
        row = "INSERT INTO jobs (id, state, created, options) VALUES (?, 'failed', ?, ?)"
        db.execute(row, ("broken", now, "{not json"))
        db.execute(row, ("infinite", now, '{"end": Infinity, "roi": [NaN]}'))
        db.commit()
        db.close()
        r = c.get("/api/v1/jobs")
        assert r.status_code == 200, r.text
        body = r.json()
        assert {j["id"] for j in body["jobs"]} == {good, "infinite"}
        assert [u["id"] for u in body["unreadable"]] == ["broken"]
        assert "cannot be read" in body["unreadable"][0]["error"]
        inf = c.get("/api/v1/jobs/infinite")
        assert inf.status_code == 200 and inf.json()["options"] == {"end": None, "roi": [None]}
        events = c.get("/api/v1/jobs/infinite/events").text
        assert "Infinity" not in events and "NaN" not in events
        bad = c.get("/api/v1/jobs/broken")
        assert bad.status_code == 409 and bad.json()["field"] == "job_id"
        assert c.delete("/api/v1/jobs/broken").json()["deleted"] is True
        assert c.get("/api/v1/jobs").json()["unreadable"] == []
    with TestClient(create_app(data_dir=tmp_path, runner=quick)) as c:  # and after a restart
        assert c.get("/api/v1/jobs").status_code == 200


def test_a_bad_queued_row_fails_its_job_not_the_worker(tmp_path):
    store = JobStore(tmp_path)
    store._db.execute(
        "INSERT INTO jobs (id, state, created, options) VALUES ('bad', 'queued', 0, '[')"
    )
    m = JobManager(store, quick)
    m._enqueue("bad")
    m.start()
    try:
        _wait(lambda: store._db.execute("SELECT state FROM jobs WHERE id='bad'").fetchone()[0]
              == "failed")  # fmt: skip
        up = store.new_upload_path(".mp4")
        up.write_bytes(b"x")
        j = m.submit(up)
        _wait(lambda: m.get(j.id).state == "succeeded")  # the worker is still there
    finally:
        m.shutdown()
        store.close()


# --- checked at submit ----------------------------------------------------------------


@pytest.mark.parametrize("options, field", [
    ({"roi": "500,0,10,10"}, "options.roi"),           # outside the 320×240 frame
    ({"roi": "310,0,20,20"}, "options.roi"),           # cut by its edge
    ({"start": 3, "end": 2}, "options.end"),
    ({"start": 100}, "options.start"),                 # the clip lasts 4 s
    ({"grid": "0x0"}, "options.grid"),
    ({"grid": "100000x100000"}, "options.grid"),
    ({"roi": ["a=0,0,10,10", "a=10,10,10,10"]}, "options.roi"),
    ({"roi": "a=0,0,10,10", "expect": {"b": "0±30"}}, "options.expect"),
])  # fmt: skip
def test_what_the_video_rules_out_is_422_at_submit(video, options, field):
    r = job(video, json.dumps(options))
    assert r.status_code == 422, r.text
    assert r.json()["field"] == field


def test_a_region_in_the_frame_is_accepted(tmp_path):
    def check(path, **kw):
        return quick(path, **kw)

    check.check_options = lambda o: o  # a runner that vets video options
    with TestClient(create_app(data_dir=tmp_path, runner=check)) as c:
        assert job(c, '{"roi": "0,0,320,240", "start": 1}').status_code == 202
        assert job(c, '{"roi": "0,0,321,240"}').status_code == 422


# --- time limit, re-run ---------------------------------------------------------------


def test_a_job_over_the_time_limit_fails_saying_so(tmp_path):
    store = JobStore(tmp_path)
    m = JobManager(store, watching, timeout_s=0.3)
    m.start()
    try:
        up = store.new_upload_path(".mp4")
        up.write_bytes(b"x")
        j = m.submit(up)
        _wait(lambda: m.get(j.id).done)
        done = m.get(j.id)
        assert done.state == "failed" and "limit of 0.3 s" in done.error
    finally:
        m.shutdown()
        store.close()


def test_rerun(tmp_path):
    with TestClient(create_app(data_dir=tmp_path, runner=watching)) as c:
        first = c.post("/api/v1/jobs", files={"file": ("a.mp4", b"0123")}).json()["id"]
        assert c.post(f"/api/v1/jobs/{first}/rerun").status_code == 409  # still running
        c.delete(f"/api/v1/jobs/{first}")
        _wait(lambda: c.get(f"/api/v1/jobs/{first}").json()["done"])
        r = c.post(f"/api/v1/jobs/{first}/rerun")
        assert r.status_code == 202, r.text
        again = r.json()
        assert again["id"] != first and again["filename"] == "a.mp4"
        assert r.headers["location"] == f"/api/v1/jobs/{again['id']}"
        assert c.post("/api/v1/jobs/nope/rerun").status_code == 404
        c.delete(f"/api/v1/jobs/{again['id']}")


def test_half_written_files_are_removed_at_start(tmp_path):
    JobStore(tmp_path).close()
    (tmp_path / "files" / "job1").mkdir()
    left = [tmp_path / "files" / "job1" / ".annotated.123.tmp.mp4", tmp_path / "uploads" / "x.part"]
    kept = tmp_path / "files" / "job1" / "annotated.mp4"
    for p in [*left, kept]:
        p.write_bytes(b"x")
    JobStore(tmp_path).close()
    assert not any(p.exists() for p in left) and kept.exists()


def test_429_says_when_to_retry(tmp_path):
    with TestClient(create_app(data_dir=tmp_path, runner=quick, max_waiting_jobs=0)) as c:
        r = c.post("/api/v1/jobs", files={"file": ("a.mp4", b"0123")})
        assert r.status_code == 429 and int(r.headers["retry-after"]) > 0


# --- error bodies ---------------------------------------------------------------------

JSON = {"content-type": "application/json"}


@pytest.mark.parametrize("body, headers, field", [
    (b"null", JSON, "body"),
    (b'{"dx": null, "dy": 1, "dt": 1}', JSON, "dx"),
    (b'{"dx": 1, "dy": 1, "dt": 1}', {"content-type": "text/plain"}, "body"),
    (b'{"dx": "\xff", "dy": 1, "dt": 1}', JSON, "body"),
    (b'{"dx": ' + b"9" * 5000 + b', "dy": 1, "dt": 1}', JSON, "body"),
    (b'{"dx": 1, "dy": 1, "fps": 1e-320}', JSON, "fps"),
    (b'{"dx": Infinity, "dy": 1, "dt": 1}', JSON, "dx"),
])  # fmt: skip
def test_motion_errors_name_their_field(video, body, headers, field):
    r = video.post("/api/v1/motion", content=body, headers=headers)
    assert 400 <= r.status_code < 500 and r.headers["content-type"] == "application/json"
    err = r.json()
    assert err["field"] == field, err
    assert err["errors"][0]["field"] == field
    if field == "fps":
        assert "dt" not in err["message"]


def test_flow_errors_name_their_field(video):
    bad = video.post(
        "/api/v1/flow", content=b"garbage",
        headers={"content-type": "multipart/form-data; boundary=xx"},
    )  # fmt: skip
    assert bad.status_code == 400 and bad.json()["field"] == "body"
    text = video.post("/api/v1/flow", data={"frame0": "text", "frame1": "text"})
    assert text.status_code == 422 and text.json()["field"] in ("frame0", "frame1")
    assert "file" in text.json()["message"]


def test_the_size_limit_names_the_upload_field(tmp_path):
    with TestClient(create_app(data_dir=tmp_path, runner=quick, max_upload_mb=0.01)) as c:
        big = b"x" * 200_000
        r = c.post("/api/v1/flow", files={"frame0": ("a.png", big), "frame1": ("b.png", big)})
        assert r.status_code == 413 and r.json()["field"] == "frame0"
        r = c.post("/api/v1/uploads", files={"file": ("a.mp4", big)})
        assert r.status_code == 413 and r.json()["field"] == "file"


def test_web_messages_name_options_not_cli_flags():
    from flowdir.web.errors import error_body

    body = error_body(422, "frames/%04d.png: an image sequence needs --fps; see --m-per-px")
    assert body["message"] == "frames/%04d.png: an image sequence needs fps; see m_per_px"


def test_openapi_documents_the_error_answers(video):
    schema = video.get("/openapi.json").json()
    assert "HTTPValidationError" not in schema["components"]["schemas"]
    post = schema["paths"]["/api/v1/jobs"]["post"]["responses"]
    assert {"202", "404", "413", "422", "429"} <= set(post)
    assert "Retry-After" in post["429"]["headers"]
    for path, item in schema["paths"].items():
        for method, op in item.items():
            for code, resp in op["responses"].items():
                if code.startswith("4"):
                    ref = resp["content"]["application/json"]["schema"]["$ref"]
                    assert ref.endswith("/ErrorBody"), (path, method, code)
    err = schema["components"]["schemas"]["ErrorBody"]
    assert set(err["required"]) == {"error", "message", "field", "errors"}


def test_redoc_loads_nothing_from_outside(video):
    page = video.get("/redoc")
    assert page.status_code == 200
    assert "https://" not in page.text and "http://" not in page.text
    assert "fonts.googleapis" not in page.text
    js_url = page.text.split('<script src="')[1].split('"')[0]
    js = video.get(js_url)
    assert js.status_code == 200 and b"cdn.redoc.ly" not in js.content
    assert "img-src 'self'" in page.headers["content-security-policy"]


# --- a real server, stopped ------------------------------------------------------------


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(data: Path, port: int) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "flowdir", "serve", "--port", str(port), "--data-dir", str(data),
         "--no-access-log", "--log-level", "warning"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    _wait(lambda: _up(port) or proc.poll() is not None, timeout=60)
    assert proc.poll() is None, proc.stderr.read().decode()
    return proc


def _up(port: int) -> bool:
    try:
        return httpx.get(f"http://127.0.0.1:{port}/api/v1/info", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


def test_sigterm_stops_the_server_with_a_stream_open(tmp_path):
    data, port = tmp_path / "data", _port()
    base = f"http://127.0.0.1:{port}"
    proc = _serve(data, port)
    try:
        r = httpx.post(f"{base}/api/v1/jobs", data={"upload": "sample",
                       "options": '{"method": "balanced"}'}, timeout=30)  # fmt: skip
        assert r.status_code == 202, r.text
        job_id = r.json()["id"]
        _wait(lambda: httpx.get(f"{base}/api/v1/jobs/{job_id}").json()["state"] == "running")
        lines: list[str] = []

        def follow() -> None:
            try:
                with httpx.stream("GET", f"{base}/api/v1/jobs/{job_id}/events", timeout=60) as s:
                    for line in s.iter_lines():
                        lines.append(line)
            except httpx.HTTPError:
                lines.append("(broken)")

        t = threading.Thread(target=follow, daemon=True)
        t.start()
        _wait(lambda: any(x.startswith("event: progress") for x in lines))
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(15)
        took = time.monotonic() - sent
        t.join(5)
        assert took < 6.0, f"the server took {took:.1f} s to stop"
        assert not t.is_alive()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    proc = _serve(data, port)
    try:
        j = httpx.get(f"{base}/api/v1/jobs/{job_id}").json()
        assert j["state"] == "failed", j
        assert "upload the file again" not in j["error"] and "/rerun" in j["error"]
        again = httpx.post(f"{base}/api/v1/jobs/{job_id}/rerun")
        assert again.status_code == 202, again.text
        httpx.delete(f"{base}/api/v1/jobs/{again.json()['id']}")
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(15)


# --- helpers --------------------------------------------------------------------------


def _wait(predicate, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError("timed out waiting")


def _png(w: int, h: int) -> bytes:
    import cv2
    import numpy as np

    rng = np.random.default_rng(0)
    ok, buf = cv2.imencode(".png", rng.integers(0, 255, (h, w), dtype=np.uint8))
    assert ok
    return buf.tobytes()


# --- decompression bombs ----------------------------------------------------------------


def _bomb_png(w: int, h: int) -> bytes:
    """A PNG whose header says w×h (its data is cut short: a decoder would try)."""
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + body))
        return struct.pack(">I", len(body)) + kind + body + crc

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 4096))


def _bomb_jpeg(w: int, h: int) -> bytes:
    """A real small JPEG with its SOF0 size rewritten to w×h."""
    import struct

    import cv2
    import numpy as np

    _, buf = cv2.imencode(".jpg", np.zeros((16, 16), np.uint8))
    data = bytearray(buf.tobytes())
    i = data.index(b"\xff\xc0")
    data[i + 5 : i + 9] = struct.pack(">HH", h, w)
    return bytes(data)


@pytest.mark.parametrize("make", [_bomb_png, _bomb_jpeg])
@pytest.mark.parametrize("which", ["frame0", "frame1"])
def test_a_huge_image_is_refused_from_its_header(video, make, which):
    small, bomb = _png(16, 16), make(20000, 20000)
    files = {"frame0": ("a", small), "frame1": ("b", small)}
    files[which] = ("bomb", bomb)
    t = time.perf_counter()
    r = video.post("/api/v1/flow", files=files)
    assert r.status_code == 413, r.text
    assert r.json()["field"] == which and "20000×20000" in r.json()["message"]
    assert time.perf_counter() - t < 2.0
