"""The jobs store and manager, and /api/v1/jobs, with small runners injected by the tests."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
import types
import warnings
from pathlib import Path

import pytest

from flowdir.web import create_app
from flowdir.web.jobs import (
    INTERRUPTED,
    JobManager,
    JobResult,
    JobStore,
    QueueFull,
    StoreLocked,
    default_data_dir,
)

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # starlette's note that it prefers httpx2
    from fastapi.testclient import TestClient

ROWS = [{"t": 0.0, "vx": 1.5, "moving": True}, {"t": 0.04, "vx": -2.0, "note": "a,b"}]


def quick(path, *, progress, cancel, outdir, filename, **options):
    """A runner that reads its file, reports progress and returns a known result."""
    size = Path(path).stat().st_size
    progress(0.5, "halfway")
    return JobResult({"bytes": size, "options": options}, ROWS, [{"kind": "start", "t": 0}])


def wait_for(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError("timed out waiting")


def upload(store, data=b"video bytes"):
    path = store.new_upload_path(".mp4")
    path.write_bytes(data)
    return path


@pytest.fixture
def store(tmp_path):
    s = JobStore(tmp_path / "data")
    yield s
    s.close()


def manager(store, runner, **kw):
    m = JobManager(store, runner, **kw)
    m.start()
    return m


def done(m, job_id):
    return wait_for(lambda: (j := m.get(job_id)) is not None and j.done and j)


# --- store and manager --------------------------------------------------------------------


def test_job_runs_and_its_result_is_stored(store):
    m = manager(store, quick)
    job = m.submit(upload(store, b"12345"), filename="clip.mp4", options={"preset": "fast"})
    assert job.state == "queued" and len(job.id) >= 22
    finished = done(m, job.id)
    m.shutdown()
    assert finished.state == "succeeded" and finished.progress == 1.0 and finished.error is None
    result = store.result(job.id)
    assert result.summary == {"bytes": 5, "options": {"preset": "fast"}}
    assert result.rows == ROWS and result.events == [{"kind": "start", "t": 0}]


def test_undefined_numbers_are_stored_as_null(store):
    nan = float("nan")
    out = JobResult({"d": nan, "ok": 1.5}, [{"v": float("inf"), "w": [nan, 2.0]}], [])
    m = manager(store, lambda path, **_: out)
    job = done(m, m.submit(upload(store)).id)
    m.shutdown()
    assert job.state == "succeeded"
    got = store.result(job.id)
    assert got.summary == {"d": None, "ok": 1.5} and got.rows == [{"v": None, "w": [None, 2.0]}]


def test_runner_may_return_any_object_with_summary_rows_events(store):
    out = types.SimpleNamespace(summary={"n": 1}, rows=({"a": 1},), events=())
    m = manager(store, lambda path, **_: out)
    job = done(m, m.submit(upload(store)).id)
    m.shutdown()
    assert job.state == "succeeded" and store.result(job.id).rows == [{"a": 1}]


@pytest.mark.parametrize(
    ("runner", "reason"),
    [
        (lambda path, **_: (_ for _ in ()).throw(ValueError("no frames in clip")), "no frames"),
        (lambda path, **_: 42, "int, which has no summary/rows/events"),
        (lambda path, *, progress, cancel: None, "unexpected keyword argument"),
        (lambda path, **_: JobResult({"path": Path("x")}, [], []), "cannot be stored"),
    ],
)
def test_a_failing_runner_fails_the_job_with_its_reason(store, runner, reason):
    m = manager(store, runner)
    job = done(m, m.submit(upload(store), options={"extra": 1}).id)
    ok = done(m, m.submit(upload(store)).id)  # the worker survived
    m.shutdown()
    assert job.state == "failed" and reason in job.error
    assert ok.state in ("succeeded", "failed")


def test_progress_is_live(store):
    release = threading.Event()

    def slow(path, *, progress, cancel, **_):
        progress(0.25, "frame 25 of 100")
        release.wait(10)
        return JobResult({}, [], [])

    m = manager(store, slow)
    job = m.submit(upload(store))
    running = wait_for(lambda: (j := m.get(job.id)).progress == 0.25 and j)
    assert running.state == "running" and running.message == "frame 25 of 100"
    release.set()
    assert done(m, job.id).state == "succeeded"
    m.shutdown()


def test_bounded_concurrency(store):
    """With 2 workers, 2 jobs run at once and the others wait in the queue."""
    lock, release = threading.Lock(), threading.Event()
    now = {"running": 0, "max": 0}

    def tracked(path, *, progress, cancel, **_):
        with lock:
            now["running"] += 1
            now["max"] = max(now["max"], now["running"])
        release.wait(10)
        with lock:
            now["running"] -= 1
        return JobResult({}, [], [])

    m = manager(store, tracked, workers=2, max_waiting=10)
    ids = [m.submit(upload(store)).id for _ in range(6)]
    wait_for(lambda: now["running"] == 2)
    time.sleep(0.1)  # give a wrongly started third job the time to show up
    states = [m.get(i).state for i in ids]
    assert states.count("running") == 2 and states.count("queued") == 4
    assert m.waiting == 4
    release.set()
    assert all(done(m, i).state == "succeeded" for i in ids)
    m.shutdown()
    assert now["max"] == 2


def test_queue_is_bounded(store):
    release = threading.Event()
    m = manager(store, lambda path, **_: release.wait(10) and JobResult({}, [], []),
                max_waiting=2)  # fmt: skip
    first = m.submit(upload(store))
    wait_for(lambda: m.get(first.id).state == "running")
    m.submit(upload(store))
    m.submit(upload(store))
    with pytest.raises(QueueFull):
        m.submit(upload(store))
    release.set()
    m.shutdown()


def test_cancel_a_queued_job(store):
    release, calls = threading.Event(), []

    def blocking(path, **_):
        calls.append(path)
        release.wait(10)
        return JobResult({}, [], [])

    m = manager(store, blocking)
    first = m.submit(upload(store))
    wait_for(lambda: m.get(first.id).state == "running")
    second = m.submit(upload(store))
    assert m.cancel(second.id).state == "cancelled"
    release.set()
    assert done(m, first.id).state == "succeeded"
    time.sleep(0.05)
    m.shutdown()
    assert len(calls) == 1 and store.get(second.id).state == "cancelled"


def test_cancel_a_running_job_that_reports_progress(store):
    def looping(path, *, progress, cancel, **_):
        for i in range(10_000):
            progress(i / 10_000)
            time.sleep(0.001)
        return JobResult({}, [], [])

    m = manager(store, looping)
    job = m.submit(upload(store))
    wait_for(lambda: m.get(job.id).progress > 0)
    m.cancel(job.id)
    assert done(m, job.id).state == "cancelled"
    m.shutdown()
    assert store.result(job.id) is None


def test_cancel_a_running_job_that_watches_the_event(store):
    def watching(path, *, progress, cancel, **_):
        cancel.wait(10)
        return JobResult({"partial": True}, [], [])  # returns, but was cancelled

    m = manager(store, watching)
    job = m.submit(upload(store))
    wait_for(lambda: m.get(job.id).state == "running")
    m.cancel(job.id)
    assert done(m, job.id).state == "cancelled"
    m.shutdown()


def test_shutdown_marks_a_running_job_failed(store):
    m = manager(store, lambda path, *, progress, cancel, **_: cancel.wait(10))
    job = m.submit(upload(store))
    wait_for(lambda: m.get(job.id).state == "running")
    m.shutdown()
    j = store.get(job.id)
    assert j.state == "failed" and j.error == INTERRUPTED


def test_cleanup_by_age(store):
    m = manager(store, quick)
    old = done(m, m.submit(upload(store)).id)
    m.shutdown()
    queued = store.create(upload=upload(store))  # never run: not finished, never cleaned
    stray = store.uploads / "left-over.part"
    stray.write_bytes(b"x")
    old_file = store.upload_path(old)
    assert old_file.exists()
    assert store.cleanup(3600) == []  # an hour: nothing is that old yet
    later = time.time() + 7200
    assert store.cleanup(3600, now=later) == [old.id]
    assert store.get(old.id) is None and store.result(old.id) is None
    assert not old_file.exists() and not stray.exists()
    assert store.get(queued.id) is not None and store.upload_path(queued).exists()


def test_one_process_per_data_dir(store):
    with pytest.raises(StoreLocked, match="in use"):
        JobStore(store.dir)


def test_default_data_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert default_data_dir() == tmp_path / "xdg" / "flowdir"
    monkeypatch.delenv("XDG_DATA_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_data_dir() == tmp_path / "home" / ".local" / "share" / "flowdir"


CRASHING_SERVER = textwrap.dedent(
    """
    import sys, threading, time
    from flowdir.web.jobs import JobManager, JobResult, JobStore

    def runner(path, *, progress, cancel, **options):
        if options.get("block"):
            progress(0.4, "working")
            threading.Event().wait()  # until the process is killed
        return JobResult({"ok": True}, [{"i": 1}], [])

    store = JobStore(sys.argv[1])
    m = JobManager(store, runner, workers=1)
    m.start()

    def submit(**options):
        p = store.new_upload_path(".bin"); p.write_bytes(b"x")
        return m.submit(p, options=options)

    first = submit()
    while not store.get(first.id).done:
        time.sleep(0.01)
    blocked = submit(block=True)
    waiting = submit()
    while m.get(blocked.id).progress < 0.4:
        time.sleep(0.01)
    print(first.id, blocked.id, waiting.id, flush=True)
    threading.Event().wait()
    """
)


def test_restart_after_a_crash(tmp_path):
    """Kill the process mid-job: finished jobs stay readable, the interrupted one is failed
    with a reason, and the one still queued runs after the restart."""
    data = tmp_path / "data"
    proc = subprocess.Popen(
        [sys.executable, "-c", CRASHING_SERVER, str(data)], stdout=subprocess.PIPE, text=True
    )
    try:
        finished, interrupted, waiting = proc.stdout.readline().split()
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    store = JobStore(data)  # the lock died with the process
    try:
        j = store.get(finished)
        assert j.state == "succeeded" and store.result(finished).rows == [{"i": 1}]
        j = store.get(interrupted)
        assert j.state == "failed" and j.error == INTERRUPTED
        assert store.get(waiting).state == "queued"
        m = manager(store, quick)
        assert done(m, waiting).state == "succeeded"
        m.shutdown()
    finally:
        store.close()


# --- the HTTP API ---------------------------------------------------------------------------


@pytest.fixture
def api(tmp_path):
    def make(runner=quick, **kw):
        app = create_app(data_dir=tmp_path / "data", runner=runner, **kw)
        return TestClient(app)

    return make


def post_file(client, name="clip.mp4", data=b"0123456789", **form):
    return client.post("/api/v1/jobs", files={"file": (name, data, "video/mp4")}, data=form)


def wait_state(client, job_id, states=("succeeded", "failed", "cancelled")):
    return wait_for(lambda: (j := client.get(f"/api/v1/jobs/{job_id}").json())["state"] in states
                    and j)  # fmt: skip


def test_upload_run_and_fetch_results(api):
    with api() as c:
        r = post_file(c, options=json.dumps({"preset": "fast"}))
        assert r.status_code == 202, r.text
        job = r.json()
        assert r.headers["location"] == f"/api/v1/jobs/{job['id']}"
        assert job["filename"] == "clip.mp4" and job["options"] == {"preset": "fast"}
        assert wait_state(c, job["id"])["state"] == "succeeded"
        res = c.get(f"/api/v1/jobs/{job['id']}/results").json()
        assert res["summary"] == {"bytes": 10, "options": {"preset": "fast"}}
        assert res["rows"] == ROWS and res["job"]["progress"] == 1.0
        r = c.get(f"/api/v1/jobs/{job['id']}/results", params={"format": "csv"})
        assert r.headers["content-type"].startswith("text/csv")
        assert "attachment" in r.headers["content-disposition"]
        rows = list(csv.DictReader(io.StringIO(r.text)))
        assert list(rows[0]) == ["t", "vx", "moving", "note"]
        assert rows[0] == {"t": "0.0", "vx": "1.5", "moving": "true", "note": ""}
        assert rows[1]["note"] == "a,b"
        assert [j["id"] for j in c.get("/api/v1/jobs").json()["jobs"]] == [job["id"]]


def test_ids_are_unguessable_and_uploads_get_generated_names(api, tmp_path):
    with api() as c:
        ids = set()
        for name in ["../../escape.mp4", "/etc/passwd", "a\\..\\b.MOV", "weird name.$$$"]:
            job = post_file(c, name=name).json()
            ids.add(job["id"])
            assert "/" not in job["filename"] and "\\" not in job["filename"]
        assert len(ids) == 4 and all(len(i) >= 22 for i in ids)
        for i in ids:
            wait_state(c, i)
    stored = sorted(p.name for p in (tmp_path / "data" / "uploads").iterdir())
    assert len(stored) == 4
    assert all(len(n.split(".")[0]) == 32 for n in stored)  # 128 random bits, hex
    assert {Path(n).suffix for n in stored} == {".mp4", "", ".mov"}
    assert not (tmp_path / "escape.mp4").exists()


def test_too_large_upload(api):
    with api(max_upload_mb=0.01) as c:  # 10 KiB
        r = post_file(c, data=b"x" * 20_000)
        assert r.status_code == 413 and r.json()["field"] == "file"
        assert "limit of 0.01 MiB" in r.json()["message"]
        assert post_file(c, data=b"x" * 9_000).status_code == 202


def test_too_large_upload_without_content_length(api):
    """A chunked upload is counted as it arrives and cut off at the limit."""
    boundary = "flowdirtestboundary"
    head = (
        f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="a.mp4"\r\n'
        "Content-Type: video/mp4\r\n\r\n"
    ).encode()

    def body():
        yield head
        for _ in range(100):
            yield b"x" * 1024
        yield f"\r\n--{boundary}--\r\n".encode()

    with api(max_upload_mb=0.01) as c:
        r = c.post(
            "/api/v1/jobs",
            content=body(),
            headers={"content-type": f"multipart/form-data; boundary={boundary}"},
        )
        assert r.status_code == 413 and r.json()["field"] == "file"
        assert c.get("/api/v1/jobs").json()["jobs"] == []


@pytest.mark.parametrize(
    ("files", "data", "field"),
    [
        (None, {"options": "{}"}, "file"),
        ({"file": ("a.mp4", b"", "video/mp4")}, None, "file"),
        ({"file": ("a.mp4", b"abc", "video/mp4")}, {"options": "{not json"}, "options"),
        ({"file": ("a.mp4", b"abc", "video/mp4")}, {"options": "[1]"}, "options"),
        ({"file": ("a.mp4", b"abc", "video/mp4")}, {"options": '{"cancel": 1}'}, "options"),
    ],
)
def test_bad_uploads(api, files, data, field):
    with api() as c:
        r = c.post("/api/v1/jobs", files=files, data=data)
        assert r.status_code == 422, r.text
        assert r.json()["field"] == field


def test_unknown_job_id(api):
    with api() as c:
        for method, url in [
            ("GET", "/api/v1/jobs/nope"),
            ("GET", "/api/v1/jobs/nope/results"),
            ("GET", "/api/v1/jobs/nope/events"),
            ("DELETE", "/api/v1/jobs/nope"),
        ]:
            r = c.request(method, url)
            assert r.status_code == 404, url
            assert r.json()["field"] == "job_id" and "nope" in r.json()["message"]


def test_results_before_the_job_is_done(api):
    release = threading.Event()

    def slow(path, *, progress, cancel, **_):
        progress(0.3)
        release.wait(10)
        return JobResult({}, [], [])

    with api(slow) as c:
        job = post_file(c).json()
        wait_for(lambda: c.get(f"/api/v1/jobs/{job['id']}").json()["progress"] == 0.3)
        r = c.get(f"/api/v1/jobs/{job['id']}/results")
        assert r.status_code == 409 and "running (30%)" in r.json()["message"]
        release.set()
        wait_state(c, job["id"])


def test_failed_job_results_explain_why(api):
    def broken(path, **_):
        raise ValueError("not a video file")

    with api(broken) as c:
        job = post_file(c).json()
        assert wait_state(c, job["id"])["error"] == "not a video file"
        r = c.get(f"/api/v1/jobs/{job['id']}/results")
        assert r.status_code == 409 and "not a video file" in r.json()["message"]


def test_cancel_and_delete_over_http(api, tmp_path):
    def watching(path, *, progress, cancel, **_):
        while not cancel.is_set():
            progress(0.1, "busy")
            time.sleep(0.005)
        return JobResult({}, [], [])

    with api(watching) as c:
        job = post_file(c).json()
        wait_state(c, job["id"], ("running",))
        r = c.delete(f"/api/v1/jobs/{job['id']}")
        assert r.status_code == 202 and r.json()["deleted"] is False
        assert wait_state(c, job["id"])["state"] == "cancelled"
        r = c.delete(f"/api/v1/jobs/{job['id']}")  # finished: now it is deleted
        assert r.status_code == 200 and r.json()["deleted"] is True
        assert c.get(f"/api/v1/jobs/{job['id']}").status_code == 404
    assert list((tmp_path / "data" / "uploads").iterdir()) == []


def test_queue_full_is_429(api):
    release = threading.Event()
    with api(lambda path, **_: release.wait(10) and JobResult({}, [], []), max_waiting_jobs=1) as c:
        first = post_file(c).json()
        wait_state(c, first["id"], ("running",))
        assert post_file(c).status_code == 202
        r = post_file(c)
        assert r.status_code == 429 and "waiting" in r.json()["message"]
        release.set()


def test_progress_as_server_sent_events(api):
    step = threading.Event()

    def stepping(path, *, progress, cancel, **_):
        progress(0.5, "half")
        step.wait(10)
        return JobResult({}, [], [])

    with api(stepping) as c:
        job = post_file(c).json()
        events = []
        with c.stream("GET", f"/api/v1/jobs/{job['id']}/events") as r:
            assert r.headers["content-type"].startswith("text/event-stream")
            name = None
            for line in r.iter_lines():
                if line.startswith("event: "):
                    name = line[7:]
                elif line.startswith("data: "):
                    events.append((name, json.loads(line[6:])))
                    if events[-1][1].get("progress") == 0.5:
                        step.set()
                    if name == "end":
                        break
    assert events[-1][0] == "end" and events[-1][1]["state"] == "succeeded"
    assert any(e[1]["state"] == "running" and e[1]["message"] == "half" for e in events)


def test_upload_limit_stops_reading_at_the_limit():
    """The middleware counts body chunks as the app reads them and stops at the limit."""
    import asyncio

    from flowdir.web.app import _UploadLimit
    from flowdir.web.errors import ApiError

    read = 0

    async def app(scope, receive, send):
        nonlocal read
        while True:
            message = await receive()
            read += len(message["body"])
            if not message.get("more_body"):
                return

    sent = 0

    async def receive():  # 100 kB in 1 kB chunks
        nonlocal sent
        sent += 1
        return {"type": "http.request", "body": b"x" * 1000, "more_body": sent < 100}

    scope = {"type": "http", "path": "/api/v1/jobs", "method": "POST", "headers": []}
    with pytest.raises(ApiError) as err:
        asyncio.run(_UploadLimit(app, {"/api/v1/jobs": 10_500}, "too big")(scope, receive, None))
    assert err.value.status == 413 and read == 10_000


def test_chunked_upload_over_a_real_socket(tmp_path):
    """No Content-Length, over a socket: still a 413 JSON answer, and nothing kept."""
    import asyncio

    import httpx
    import uvicorn

    app = create_app(data_dir=tmp_path / "data", runner=quick, max_upload_mb=0.5)
    config = uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning", lifespan="on")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    wait_for(lambda: server.started)
    port = server.servers[0].sockets[0].getsockname()[1]
    boundary = "b0undary"

    async def body():
        yield (
            f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="a.mp4"\r\n\r\n'
        ).encode()
        for _ in range(8):  # 2 MiB
            yield b"x" * (256 * 1024)
        yield f"\r\n--{boundary}--\r\n".encode()

    async def go():
        async with httpx.AsyncClient(timeout=20) as client:
            return await client.post(
                f"http://127.0.0.1:{port}/api/v1/jobs",
                content=body(),
                headers={"content-type": f"multipart/form-data; boundary={boundary}"},
            )

    try:
        r = asyncio.run(go())
        assert r.status_code == 413 and r.json()["field"] == "file"
        assert list((tmp_path / "data" / "uploads").iterdir()) == []
    finally:
        server.should_exit = True
        thread.join(10)
