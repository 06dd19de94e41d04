"""Background jobs kept in SQLite, so that they outlive the server process.

A job is one uploaded file handed to a *runner* (for video:
:func:`flowdir.web.video_job.analyze_video_runner`). :class:`JobStore` persists
jobs, their results, their files (pictures, annotated video) and uploads under
one data directory; :class:`JobManager` runs queued jobs on a fixed number of
worker threads (a queue, so many uploads cannot exhaust memory), reports
progress, cancels, and deletes old jobs.

An upload may also be stored on its own first (:meth:`JobStore.add_upload`, so
that a page can show its first frame and let people draw a region on it) and
then given to any number of jobs; it is kept for a day after it was last used,
its file as long as a job still has it.

States: ``queued`` → ``running`` → ``succeeded`` | ``failed`` | ``cancelled``.
A job that was running when its process died is marked ``failed`` with a reason
the next time the store is opened; queued jobs are run then.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import queue
import secrets
import shutil
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

__all__ = [
    "STATES",
    "TERMINAL",
    "Job",
    "JobCancelled",
    "JobManager",
    "JobResult",
    "JobStore",
    "QueueFull",
    "Runner",
    "StoreLocked",
    "Upload",
    "default_data_dir",
]

STATES = ("queued", "running", "succeeded", "failed", "cancelled")
TERMINAL = frozenset({"succeeded", "failed", "cancelled"})

INTERRUPTED = "the server stopped while this job was running; upload the file again"
_PROGRESS_SAVE_S = 1.0  # write progress to SQLite at most this often (memory is live)
UPLOAD_KEEP_S = 86400.0  # a stored upload is forgotten this long after its last use


class JobCancelled(Exception):
    """Raised inside a runner (by its progress callback) once its job is cancelled."""


class QueueFull(Exception):
    """Too many jobs are waiting; try again later."""


class StoreLocked(RuntimeError):
    """Another process owns this data directory."""


class ProgressFn(Protocol):
    def __call__(self, fraction: float, message: str = "") -> None: ...


class Runner(Protocol):
    """What a job runs: ``runner(path, progress=, cancel=, outdir=, filename=, **options)``.

    Returns an object with ``summary`` (dict), ``rows`` (list of dicts) and
    ``events`` (list of dicts), or a :class:`JobResult`; files it writes into
    ``outdir`` (a folder of the job's own) are served with the job. ``filename`` is
    the client's name of the upload (for titles and messages; ``path`` has a
    generated one). It should stop
    soon after ``cancel`` is set; ``progress`` raises :class:`JobCancelled` then.
    Optional attributes: ``check_options(options) -> options`` vets a job's
    options before it is queued (raising ``FlowdirError`` for bad ones);
    ``deferred_files(result) -> names`` and ``render_file(name, job=, result=,
    upload=, outdir=)`` name files drawn only when first asked for, and draw one.
    """

    def __call__(
        self,
        path: Path,
        *,
        progress: ProgressFn,
        cancel: threading.Event,
        outdir: Path,
        filename: str,
        **options: Any,
    ) -> Any: ...


def default_data_dir() -> Path:
    """$XDG_DATA_HOME/flowdir, or ~/.local/share/flowdir."""
    base = os.environ.get("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local/share")
    return Path(base) / "flowdir"


# --- records -----------------------------------------------------------------------


@dataclass
class Job:
    """One job as stored. Times are Unix seconds; ``progress`` is a fraction 0…1."""

    id: str
    state: str
    created: float
    filename: str = ""
    upload: str = ""
    options: dict[str, Any] = field(default_factory=dict)
    started: float | None = None
    finished: float | None = None
    progress: float = 0.0
    message: str = ""
    error: str | None = None

    @property
    def done(self) -> bool:
        return self.state in TERMINAL

    def to_dict(self) -> dict[str, Any]:
        """The public view (the upload's stored name stays private)."""
        return {
            "id": self.id,
            "state": self.state,
            "done": self.done,
            "progress": self.progress,
            "message": self.message,
            "error": self.error,
            "filename": self.filename,
            "options": self.options,
            "created": _iso(self.created),
            "started": _iso(self.started),
            "finished": _iso(self.finished),
        }


@dataclass
class JobResult:
    """What a finished job produced."""

    summary: dict[str, Any]
    rows: list[dict[str, Any]]
    events: list[dict[str, Any]]

    @classmethod
    def of(cls, value: Any) -> JobResult:
        """A runner's return value (anything with summary/rows/events) as a JobResult."""
        if isinstance(value, JobResult):
            return value
        try:
            return cls(dict(value.summary), list(value.rows), list(value.events))
        except (AttributeError, TypeError) as exc:
            raise TypeError(
                f"the runner returned {type(value).__name__}, which has no summary/rows/events"
            ) from exc


def _iso(t: float | None) -> str | None:
    if t is None:
        return None
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(t)) + f".{int(t % 1 * 1000):03d}Z"


# --- the store -----------------------------------------------------------------------

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    state TEXT NOT NULL,
    created REAL NOT NULL,
    filename TEXT NOT NULL DEFAULT '',
    upload TEXT NOT NULL DEFAULT '',
    options TEXT NOT NULL DEFAULT '{}',
    started REAL,
    finished REAL,
    progress REAL NOT NULL DEFAULT 0,
    message TEXT NOT NULL DEFAULT '',
    error TEXT
);
CREATE TABLE IF NOT EXISTS results (
    id TEXT PRIMARY KEY REFERENCES jobs(id) ON DELETE CASCADE,
    summary TEXT NOT NULL,
    rows TEXT NOT NULL,
    events TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS uploads (
    id TEXT PRIMARY KEY,
    file TEXT NOT NULL,
    filename TEXT NOT NULL DEFAULT '',
    used REAL NOT NULL,
    info TEXT NOT NULL DEFAULT '{}'
);
"""
_COLUMNS = ("id", "state", "created", "filename", "upload", "options", "started", "finished",
            "progress", "message", "error")  # fmt: skip
_INSERT = f"INSERT INTO jobs ({', '.join(_COLUMNS)}) VALUES ({', '.join('?' * len(_COLUMNS))})"


@dataclass
class Upload:
    """A stored upload; ``info`` is what the server found in it, ``used`` when it last was."""

    id: str
    file: str
    filename: str
    used: float
    info: dict[str, Any]


class JobStore:
    """Jobs, results, files and uploads under ``data_dir``.

    ``jobs.sqlite3`` holds the jobs, results and stored uploads, ``uploads/``
    the uploaded files (under generated names), ``files/<job id>/`` what each job
    wrote (pictures, annotated video).

    One process owns a data directory at a time (an exclusive lock on
    ``jobs.lock``); opening it marks the jobs that were running when the last
    owner died as failed. Thread-safe.
    """

    def __init__(self, data_dir: str | os.PathLike[str]) -> None:
        self.dir = Path(data_dir)
        self.uploads = self.dir / "uploads"
        self.uploads.mkdir(parents=True, exist_ok=True)
        self.files = self.dir / "files"
        self.files.mkdir(exist_ok=True)
        self._lockfile = open(self.dir / "jobs.lock", "a+")
        try:
            fcntl.flock(self._lockfile, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lockfile.close()
            raise StoreLocked(
                f"data directory {self.dir} is in use by another flowdir server; "
                "stop it or choose another --data-dir"
            ) from None
        self._lock = threading.Lock()
        self._db = sqlite3.connect(
            self.dir / "jobs.sqlite3", check_same_thread=False, isolation_level=None
        )
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA foreign_keys=ON")
        self._db.executescript(_SCHEMA)
        self._mark_interrupted()

    def close(self) -> None:
        with self._lock:
            self._db.close()
        self._lockfile.close()

    @contextlib.contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def _mark_interrupted(self) -> None:
        with self._tx() as db:
            db.execute(
                "UPDATE jobs SET state='failed', error=?, finished=? WHERE state='running'",
                (INTERRUPTED, time.time()),
            )

    # -- jobs --

    def new_upload_path(self, suffix: str = "") -> Path:
        """A fresh path in ``uploads/`` with a generated name (never a client's)."""
        return self.uploads / f"{secrets.token_hex(16)}{suffix}"

    def create(
        self,
        *,
        upload: Path,
        filename: str = "",
        options: dict | None = None,
        from_upload: str | None = None,
    ) -> Job:
        """A queued job on ``upload``, a file in ``uploads/``.

        ``from_upload`` names the stored upload (:meth:`add_upload`) the file is, which
        then counts as used; KeyError when it is gone.
        """
        job = Job(
            id=secrets.token_urlsafe(16),
            state="queued",
            created=time.time(),
            filename=filename,
            upload=upload.name,
            options=dict(options or {}),
        )
        with self._tx() as db:
            if from_upload is not None:
                done = db.execute(
                    "UPDATE uploads SET used=? WHERE id=?", (job.created, from_upload)
                )
                if not done.rowcount:
                    raise KeyError(from_upload)
            db.execute(_INSERT, self._row(job))
        return job

    @staticmethod
    def _row(job: Job) -> tuple:
        return tuple(
            json.dumps(job.options) if c == "options" else getattr(job, c) for c in _COLUMNS
        )

    @staticmethod
    def _job(row: tuple) -> Job:
        values = dict(zip(_COLUMNS, row, strict=True))
        values["options"] = json.loads(values["options"])
        return Job(**values)

    def get(self, job_id: str) -> Job | None:
        with self._lock:
            row = self._db.execute(
                f"SELECT {', '.join(_COLUMNS)} FROM jobs WHERE id=?", (job_id,)
            ).fetchone()
        return None if row is None else self._job(row)

    def jobs(self, state: str | None = None) -> list[Job]:
        """All jobs (or those in ``state``), oldest first."""
        sql = f"SELECT {', '.join(_COLUMNS)} FROM jobs"
        args: tuple = ()
        if state is not None:
            sql, args = sql + " WHERE state=?", (state,)
        with self._lock:
            rows = self._db.execute(sql + " ORDER BY created", args).fetchall()
        return [self._job(r) for r in rows]

    def update(self, job_id: str, **values: Any) -> None:
        unknown = set(values) - set(_COLUMNS[1:])
        if unknown:
            raise ValueError(f"unknown job field(s): {', '.join(sorted(unknown))}")
        if "options" in values:
            values["options"] = json.dumps(values["options"])
        sets = ", ".join(f"{k}=?" for k in values)
        with self._tx() as db:
            db.execute(f"UPDATE jobs SET {sets} WHERE id=?", (*values.values(), job_id))

    def upload_path(self, job: Job | Upload) -> Path:
        return self.uploads / (job.upload if isinstance(job, Job) else job.file)

    def files_dir(self, job_id: str) -> Path:
        """The folder of a job's files (made when the job runs)."""
        return self.files / job_id

    # -- uploads stored for jobs to come --

    def add_upload(self, path: Path, *, filename: str = "", info: dict | None = None) -> Upload:
        """Keep ``path`` (already in ``uploads/``) for jobs to use later."""
        up = Upload(secrets.token_urlsafe(16), path.name, filename, time.time(), dict(info or {}))
        with self._tx() as db:
            db.execute(
                "INSERT INTO uploads VALUES (?, ?, ?, ?, ?)",
                (up.id, up.file, up.filename, up.used, json.dumps(up.info)),
            )
        return up

    def get_upload(self, upload_id: str) -> Upload | None:
        with self._lock:
            row = self._db.execute(
                "SELECT id, file, filename, used, info FROM uploads WHERE id=?", (upload_id,)
            ).fetchone()
        return None if row is None else Upload(*row[:4], json.loads(row[4]))

    def delete_upload(self, upload_id: str) -> bool:
        up = self.get_upload(upload_id)
        if up is None:
            return False
        with self._tx() as db:
            db.execute("DELETE FROM uploads WHERE id=?", (upload_id,))
        self._unlink_unused(up.file)
        return True

    def _unlink_unused(self, file: str) -> None:
        """Delete an upload file that neither a job nor a stored upload still has."""
        with self._lock:
            used = self._db.execute(
                "SELECT 1 FROM jobs WHERE upload=? UNION SELECT 1 FROM uploads WHERE file=?",
                (file, file),
            ).fetchone()
        if used is None:
            (self.uploads / file).unlink(missing_ok=True)

    # -- results --

    def save_result(self, job_id: str, result: JobResult, **job_values: Any) -> None:
        """Store a result and update the job in one transaction (NaN and ±inf become null)."""
        data = (_json(result.summary), _json(result.rows), _json(result.events))
        sets = ", ".join(f"{k}=?" for k in job_values)
        with self._tx() as db:
            db.execute("INSERT OR REPLACE INTO results VALUES (?, ?, ?, ?)", (job_id, *data))
            if job_values:
                db.execute(f"UPDATE jobs SET {sets} WHERE id=?", (*job_values.values(), job_id))

    def result(self, job_id: str) -> JobResult | None:
        with self._lock:
            row = self._db.execute(
                "SELECT summary, rows, events FROM results WHERE id=?", (job_id,)
            ).fetchone()
        return None if row is None else JobResult(*(json.loads(v) for v in row))

    # -- removal --

    def delete(self, job_id: str) -> bool:
        """Remove a job, its result and its upload. False when there was no such job."""
        job = self.get(job_id)
        if job is None:
            return False
        with self._tx() as db:
            db.execute("DELETE FROM jobs WHERE id=?", (job_id,))
        if job.upload:
            self._unlink_unused(job.upload)
        shutil.rmtree(self.files_dir(job_id), ignore_errors=True)
        return True

    def cleanup(self, max_age_s: float, now: float | None = None) -> list[str]:
        """Delete finished jobs older than ``max_age_s``, old stored uploads and stray files.

        Age counts from when the job finished; a stored upload goes ``UPLOAD_KEEP_S``
        (or ``max_age_s`` when that is shorter) after its last use. Returns the
        deleted job ids.
        """
        now = time.time() if now is None else now
        cutoff = now - max_age_s
        with self._lock:
            stale = [
                r[0]
                for r in self._db.execute(
                    "SELECT id FROM uploads WHERE used < ?", (now - min(max_age_s, UPLOAD_KEEP_S),)
                )
            ]
        for upload_id in stale:
            self.delete_upload(upload_id)
        with self._lock:
            old = [
                r[0]
                for r in self._db.execute(
                    "SELECT id FROM jobs WHERE state IN ('succeeded','failed','cancelled') "
                    "AND COALESCE(finished, created) < ?",
                    (cutoff,),
                )
            ]
        for job_id in old:
            self.delete(job_id)
        with self._lock:
            known = {r[0] for r in self._db.execute("SELECT upload FROM jobs")}
            known |= {r[0] for r in self._db.execute("SELECT file FROM uploads")}
            ids = {r[0] for r in self._db.execute("SELECT id FROM jobs")}
        for path in self.uploads.iterdir():
            if path.name not in known and path.stat().st_mtime < cutoff:
                path.unlink(missing_ok=True)
        for path in self.files.iterdir():
            if path.name not in ids and path.stat().st_mtime < cutoff:
                shutil.rmtree(path, ignore_errors=True)
        return old


# --- running ---------------------------------------------------------------------------


@dataclass
class _Live:
    cancel: threading.Event = field(default_factory=threading.Event)
    started: bool = False
    progress: float = 0.0
    message: str = ""
    saved: float = 0.0


class JobManager:
    """Runs the store's jobs with ``runner`` on ``workers`` threads.

    Parameters
    ----------
    store : JobStore
    runner : Runner
        Called as ``runner(path, progress=fn, cancel=event, **job.options)``.
    workers : int
        Jobs that run at once; the rest wait in a queue.
    max_waiting : int
        Queued jobs accepted before :meth:`submit` raises :class:`QueueFull`.
    keep_s : float
        Finished jobs (with results and uploads) are deleted this long after
        they finished; checked at start and every ``cleanup_every_s`` seconds.
    """

    def __init__(
        self,
        store: JobStore,
        runner: Runner | Callable[..., Any],
        *,
        workers: int = 1,
        max_waiting: int = 16,
        keep_s: float = 7 * 86400.0,
        cleanup_every_s: float = 600.0,
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be ≥ 1; got {workers}")
        self.store = store
        self.runner = runner
        self.workers = workers
        self.max_waiting = max_waiting
        self.keep_s = keep_s
        self.cleanup_every_s = cleanup_every_s
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._live: dict[str, _Live] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    # -- life cycle --

    def start(self) -> None:
        self.store.cleanup(self.keep_s)
        for job in self.store.jobs("queued"):  # left waiting by the last process
            self._enqueue(job.id)
        for i in range(self.workers):
            t = threading.Thread(target=self._work, name=f"flowdir-job-{i}", daemon=True)
            t.start()
            self._threads.append(t)
        t = threading.Thread(target=self._sweep, name="flowdir-job-cleanup", daemon=True)
        t.start()
        self._threads.append(t)

    def shutdown(self, timeout: float = 10.0) -> None:
        """Stop the workers; running jobs are cancelled and marked failed (queued ones wait)."""
        self._stop.set()
        with self._lock:
            for live in self._live.values():
                live.cancel.set()
        for _ in range(self.workers):
            self._queue.put(None)
        deadline = time.monotonic() + timeout
        for t in self._threads:
            t.join(max(0.0, deadline - time.monotonic()))

    # -- public --

    @property
    def waiting(self) -> int:
        with self._lock:
            return sum(
                1 for live in self._live.values() if not live.started and not live.cancel.is_set()
            )

    def check_capacity(self) -> None:
        """Raise :class:`QueueFull` when no more jobs may wait."""
        if self.waiting >= self.max_waiting:
            raise QueueFull(f"{self.waiting} jobs are already waiting; try again later")

    def submit(
        self,
        upload: Path,
        *,
        filename: str = "",
        options: dict | None = None,
        from_upload: str | None = None,
    ) -> Job:
        """Queue a job on a file already stored in ``store.uploads``.

        ``from_upload`` names the stored upload (:meth:`JobStore.add_upload`) the file
        is; KeyError when that upload is gone.
        """
        self.check_capacity()
        job = self.store.create(
            upload=upload, filename=filename, options=options, from_upload=from_upload
        )
        self._enqueue(job.id)
        return job

    def get(self, job_id: str) -> Job | None:
        """The job with its live progress."""
        job = self.store.get(job_id)
        with self._lock:
            live = self._live.get(job_id)
        if job is not None and live is not None and job.state == "running":
            job.progress, job.message = live.progress, live.message
        return job

    def cancel(self, job_id: str) -> Job | None:
        """Cancel a queued or running job (a running one stops at its next check)."""
        with self._lock:
            live = self._live.get(job_id)
            if live is not None:
                live.cancel.set()
        job = self.store.get(job_id)
        if job is not None and job.state == "queued":
            self._finish(job_id, "cancelled", message="cancelled before it started")
        return self.get(job_id)

    # -- internals --

    def _enqueue(self, job_id: str) -> None:
        with self._lock:
            self._live[job_id] = _Live()
        self._queue.put(job_id)

    def _finish(self, job_id: str, state: str, **values: Any) -> None:
        self.store.update(job_id, state=state, finished=time.time(), **values)

    def _work(self) -> None:
        while not self._stop.is_set():
            job_id = self._queue.get()
            if job_id is None:
                return
            try:
                self._run(job_id)
            finally:
                with self._lock:
                    self._live.pop(job_id, None)

    def _run(self, job_id: str) -> None:
        job = self.store.get(job_id)
        with self._lock:
            live = self._live[job_id]
        if job is None or job.state != "queued":
            return
        if live.cancel.is_set():
            self._finish(job_id, "cancelled", message="cancelled before it started")
            return
        live.started, live.saved = True, time.monotonic()
        self.store.update(job_id, state="running", started=time.time(), message="started")

        def progress(fraction: float, message: str = "") -> None:
            if live.cancel.is_set():
                raise JobCancelled(job_id)
            f = float(fraction)
            if math.isfinite(f):
                live.progress = min(1.0, max(0.0, f))
            live.message = str(message)[:500]
            now = time.monotonic()
            if now - live.saved >= _PROGRESS_SAVE_S:
                live.saved = now
                self.store.update(job_id, progress=live.progress, message=live.message)

        path = self.store.upload_path(job)
        outdir = self.store.files_dir(job_id)
        outdir.mkdir(exist_ok=True)
        try:
            value = self.runner(
                path,
                progress=progress,
                cancel=live.cancel,
                outdir=outdir,
                filename=job.filename,
                **job.options,
            )
            if live.cancel.is_set():
                raise JobCancelled(job_id)
            result = JobResult.of(value)
        except JobCancelled:
            if self._stop.is_set():
                self._finish(job_id, "failed", error=INTERRUPTED, message="")
            else:
                self._finish(job_id, "cancelled", message="cancelled", progress=live.progress)
            return
        except Exception as exc:  # a job's failure must not take the worker down
            # The library names the file it could not read: the client's name, not ours.
            reason = _reason(exc).replace(str(path), job.filename or "the upload")
            self._finish(job_id, "failed", error=reason, progress=live.progress)
            return
        try:
            self.store.save_result(
                job_id, result, state="succeeded", finished=time.time(), progress=1.0,
                message="done",
            )  # fmt: skip
        except (TypeError, ValueError) as exc:  # not JSON: the runner's fault, not the worker's
            self._finish(job_id, "failed", error=f"the result cannot be stored: {exc}"[:1000])

    def _sweep(self) -> None:
        while not self._stop.wait(self.cleanup_every_s):
            self.store.cleanup(self.keep_s)


def _json(value: Any) -> str:
    """Strict JSON: what a page or json.loads elsewhere can read back."""
    try:
        return json.dumps(value, allow_nan=False)
    except ValueError:  # a NaN somewhere: rare, so only then walk the value
        return json.dumps(_finite(value), allow_nan=False)


def _finite(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    return v


def _reason(exc: BaseException) -> str:
    text = str(exc).strip()
    if isinstance(exc, ValueError | RuntimeError | OSError) and text:
        return text[:1000]
    return f"{type(exc).__name__}: {text}"[:1000]
