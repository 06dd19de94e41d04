"""Jobs kept in SQLite, so that they outlive the server process.

:class:`JobStore` persists jobs, their results, their files (pictures, annotated
video) and uploads under one data directory; :class:`flowdir.web.jobs.JobManager`
runs them.

An upload may also be stored on its own first (:meth:`JobStore.add_upload`, so
that a page can show its first frame and let people draw a region on it) and
then given to any number of jobs; it is kept for a day after it was last used,
its file as long as a job still has it.

States: ``queued`` → ``running`` → ``succeeded`` | ``failed`` | ``cancelled``.
A job that was running when its process died is marked ``failed`` with a reason
the next time the store is opened.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import secrets
import shutil
import sqlite3
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "INTERRUPTED",
    "INTERRUPTED_GONE",
    "STATES",
    "TERMINAL",
    "UPLOAD_KEEP_S",
    "Job",
    "JobResult",
    "JobStore",
    "StoreLocked",
    "UnreadableJob",
    "Upload",
    "default_data_dir",
    "dumps",
    "interrupted",
]

STATES = ("queued", "running", "succeeded", "failed", "cancelled")
TERMINAL = frozenset({"succeeded", "failed", "cancelled"})

#: Why a job the server stopped failed, while its file is still stored ({id}: the job's).
INTERRUPTED = (
    "the server stopped while this job was running; POST /api/v1/jobs/{id}/rerun runs it again"
)
#: The same, once its file is gone too.
INTERRUPTED_GONE = "the server stopped while this job was running; upload the file again"


def interrupted(file_kept: bool) -> str:
    """Why a job the server stopped failed, and what to do about it."""
    return INTERRUPTED if file_kept else INTERRUPTED_GONE


UPLOAD_KEEP_S = 86400.0  # a stored upload is forgotten this long after its last use


class StoreLocked(RuntimeError):
    """Another process owns this data directory."""


class UnreadableJob(ValueError):
    """A stored job row that cannot be read back (e.g. options that are not JSON)."""

    def __init__(self, job_id: str, reason: str) -> None:
        super().__init__(f"job {job_id} is stored but cannot be read: {reason}")
        self.job_id, self.reason = job_id, reason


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
            "options": _finite(self.options),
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
        self._remove_leftovers()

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
        """Jobs left running by the last process fail, with a way to run them again."""
        with self._lock:
            rows = self._db.execute("SELECT id, upload FROM jobs WHERE state='running'").fetchall()
        now = time.time()
        with self._tx() as db:
            for job_id, upload in rows:
                kept = bool(upload) and (self.uploads / upload).is_file()
                db.execute(
                    "UPDATE jobs SET state='failed', error=?, finished=? WHERE id=?",
                    (interrupted(kept), now, job_id),
                )

    def _remove_leftovers(self) -> None:
        """Half-written files of the last process: uploads being saved, videos being encoded."""
        for path in self.uploads.glob("*.part"):
            path.unlink(missing_ok=True)
        for folder in self.files.iterdir():
            if folder.is_dir():
                for path in folder.iterdir():  # .annotated.<pid>.tmp.mp4, .color.png.part
                    if path.name.endswith((".part", ".tmp.mp4")) and path.is_file():
                        path.unlink(missing_ok=True)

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
        """A row as a Job; :class:`UnreadableJob` when it does not make one."""
        values = dict(zip(_COLUMNS, row, strict=True))
        try:
            values["options"] = _finite(json.loads(values["options"]))
            if not isinstance(values["options"], dict):
                raise ValueError("its options are not a JSON object")
            for name in ("created", "started", "finished", "progress"):
                v = values[name]
                if v is not None and not (isinstance(v, int | float) and math.isfinite(v)):
                    raise ValueError(f"its {name} is {v!r}, not a finite number")
            for name in ("id", "state", "filename", "upload", "message"):
                if not isinstance(values[name], str):
                    raise ValueError(f"its {name} is {values[name]!r}, not text")
            if values["state"] not in STATES:
                raise ValueError(f"its state is {values['state']!r}")
            return Job(**values)
        except (ValueError, TypeError) as exc:
            raise UnreadableJob(str(values["id"]), str(exc)[:300]) from None

    def get(self, job_id: str) -> Job | None:
        """The job, None when there is none; :class:`UnreadableJob` when its row is bad."""
        with self._lock:
            row = self._db.execute(
                f"SELECT {', '.join(_COLUMNS)} FROM jobs WHERE id=?", (job_id,)
            ).fetchone()
        return None if row is None else self._job(row)

    def jobs(
        self, state: str | None = None, *, unreadable: list[UnreadableJob] | None = None
    ) -> list[Job]:
        """All jobs (or those in ``state``), oldest first.

        Rows that cannot be read are left out (and appended to ``unreadable``): one
        bad row must not hide the others.
        """
        sql = f"SELECT {', '.join(_COLUMNS)} FROM jobs"
        args: tuple = ()
        if state is not None:
            sql, args = sql + " WHERE state=?", (state,)
        with self._lock:
            rows = self._db.execute(sql + " ORDER BY created", args).fetchall()
        out = []
        for r in rows:
            try:
                out.append(self._job(r))
            except UnreadableJob as exc:
                if unreadable is not None:
                    unreadable.append(exc)
        return out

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
        if row is None:
            return None
        try:  # a bad row (written by hand, or by an old version) reads as none
            return JobResult(*(_finite(json.loads(v)) for v in row))
        except (ValueError, TypeError):
            return None

    # -- removal --

    def delete(self, job_id: str) -> bool:
        """Remove a job, its result and its upload. False when there was no such job.

        An unreadable row (:class:`UnreadableJob`) can be deleted too.
        """
        with self._lock:
            row = self._db.execute("SELECT upload FROM jobs WHERE id=?", (job_id,)).fetchone()
        if row is None:
            return False
        with self._tx() as db:
            db.execute("DELETE FROM jobs WHERE id=?", (job_id,))
        if isinstance(row[0], str) and row[0] and "/" not in row[0]:
            self._unlink_unused(row[0])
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


def dumps(value: Any) -> str:
    """Strict JSON of ``value`` (NaN and ±inf become null): for answers and events."""
    return _json(value)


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
