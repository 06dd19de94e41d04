"""Background jobs: a queue of uploaded files, run on worker threads.

A job is one uploaded file handed to a *runner* (for video:
:func:`flowdir.web.video_job.analyze_video_runner`). :class:`JobManager` runs the
queued jobs of a :class:`~flowdir.web.store.JobStore` (which persists them, see
:mod:`flowdir.web.store`) on a fixed number of worker threads (a queue, so many
uploads cannot exhaust memory), reports progress, cancels, and deletes old jobs.

States: ``queued`` → ``running`` → ``succeeded`` | ``failed`` | ``cancelled``.
A job that was running when its process died is marked ``failed`` with a reason
the next time the store is opened; queued jobs are run then.

The store's names (:class:`Job`, :class:`JobResult`, :class:`JobStore`,
:class:`Upload`, :class:`StoreLocked`, :func:`default_data_dir`, …) are importable
from here too.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from .errors import web_message
from .store import (
    INTERRUPTED,
    STATES,
    TERMINAL,
    Job,
    JobResult,
    JobStore,
    StoreLocked,
    UnreadableJob,
    Upload,
    default_data_dir,
    interrupted,
)
from .store import UPLOAD_KEEP_S as UPLOAD_KEEP_S  # importable here, as before

__all__ = [
    "INTERRUPTED",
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
    "UnreadableJob",
    "Upload",
    "default_data_dir",
]

_PROGRESS_SAVE_S = 1.0  # write progress to SQLite at most this often (memory is live)


class JobCancelled(Exception):
    """Raised inside a runner (by its progress callback) once its job is cancelled."""


class QueueFull(Exception):
    """Too many jobs are waiting; try again later."""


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


# --- running ---------------------------------------------------------------------------


@dataclass
class _Live:
    cancel: threading.Event = field(default_factory=threading.Event)
    started: bool = False
    progress: float = 0.0
    message: str = ""
    saved: float = 0.0
    timed_out: bool = False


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
    timeout_s : float or None
        A running job is cancelled (and fails, saying so) after this many seconds.
        Like a cancel, it takes effect at the runner's next check (the video
        runner checks between pairs: one pair's time is the worst case).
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
        timeout_s: float | None = None,
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be ≥ 1; got {workers}")
        if timeout_s is not None and not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"timeout_s must be > 0 seconds; got {timeout_s}")
        self.timeout_s = timeout_s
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

    @property
    def stopping(self) -> bool:
        """True once :meth:`stop_soon` or :meth:`shutdown` was called (event streams end)."""
        return self._stop.is_set()

    def stop_soon(self) -> None:
        """Begin shutting down: take no more work, cancel the running jobs.

        Running jobs end at their runner's next check and are marked failed with
        a way to run them again (:meth:`rerun`); queued ones wait for the next start.
        """
        self._stop.set()
        with self._lock:
            for live in self._live.values():
                live.cancel.set()

    def shutdown(self, timeout: float = 4.0) -> None:
        """Stop the workers; running jobs are cancelled and marked failed (queued ones wait)."""
        self.stop_soon()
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

    def rerun(self, job_id: str) -> Job:
        """Queue a new job on a finished job's file, with its options.

        KeyError when there is no such job; ValueError when it is not finished or
        its file is gone; :class:`QueueFull`.
        """
        job = self.store.get(job_id)
        if job is None:
            raise KeyError(job_id)
        if not job.done:
            raise ValueError(f"job {job_id} is {job.state}; only a finished job runs again")
        path = self.store.upload_path(job)
        if not job.upload or not path.is_file():
            raise ValueError(f"job {job_id}'s file is no longer stored; upload it again")
        return self.submit(path, filename=job.filename, options=job.options)

    def get(self, job_id: str) -> Job | None:
        """The job with its live progress (:class:`UnreadableJob` for a bad row)."""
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
        with self._lock:
            live = self._live[job_id]
        try:
            job = self.store.get(job_id)
        except UnreadableJob as exc:
            self._finish(job_id, "failed", error=str(exc)[:1000])
            return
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
        timer = None
        if self.timeout_s is not None:

            def expire() -> None:
                live.timed_out = True
                live.cancel.set()

            timer = threading.Timer(self.timeout_s, expire)
            timer.daemon = True
            timer.start()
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
            if live.timed_out:
                why = f"the job took longer than this server's limit of {self.timeout_s:g} s"
                self._finish(job_id, "failed", error=why, progress=live.progress)
            elif self._stop.is_set():
                why = interrupted(path.is_file())
                self._finish(job_id, "failed", error=why, message="", progress=live.progress)
            else:
                self._finish(job_id, "cancelled", message="cancelled", progress=live.progress)
            return
        except Exception as exc:  # a job's failure must not take the worker down
            # The library names the file it could not read: the client's name, not ours.
            reason = _reason(exc).replace(str(path), job.filename or "the upload")
            self._finish(job_id, "failed", error=reason, progress=live.progress)
            return
        finally:
            if timer is not None:
                timer.cancel()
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


def _reason(exc: BaseException) -> str:
    text = web_message(str(exc).strip())
    if isinstance(exc, ValueError | RuntimeError | OSError) and text:
        return text[:1000]
    return f"{type(exc).__name__}: {text}"[:1000]
