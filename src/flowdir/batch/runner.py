"""The run: find the inputs, skip the complete videos, hand the rest to a Dask client
(a local cluster or an existing one) and follow the tasks to a :class:`BatchResult`."""

from __future__ import annotations

import contextlib
import datetime
import errno
import json
import logging
import math
import os
import shutil
import socket
import time
import uuid
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..motion import FlowdirError
from ..video.options import FIELDS, AnalysisOptions, resolve
from .inputs import find_inputs
from .plan import Job, _plan, one_pass
from .store import SUMMARY_COLUMNS, _done, _existing, _metadata, _remove, _workdir, _write
from .tasks import TOPIC, _chunk_task, _finish_task, _probe, _summarize


@dataclass
class Progress:
    """Where a run stands: videos finished of this run's, pairs analysed (estimated total)."""

    videos_done: int
    videos_total: int
    pairs_done: int
    pairs_total: int | None


@dataclass
class BatchResult:
    """What :func:`run` returns.

    ``summaries``: one per input, in input order (``status`` ``ok`` or ``error``);
    ``computed``/``skipped``: video ids analysed by this run / found complete;
    ``resumed``: those of ``computed`` that reused chunks of an earlier run;
    ``chunks_run`` and ``chunks_reused``: chunk tasks that computed / found their file
    from before; ``pairs_reused``: the pairs of those reused chunks; ``one_pass``: the
    videos run as one chunk although ``chunk_seconds`` was given (tracks and line
    counts need one pass: objects on, or counting lines).
    """

    out: Path
    summaries: list[dict[str, Any]]
    computed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    resumed: list[str] = field(default_factory=list)
    chunks_run: int = 0
    chunks_reused: int = 0
    pairs_reused: int = 0
    one_pass: list[str] = field(default_factory=list)
    dashboard: str | None = None
    seconds: float = 0.0

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [s for s in self.summaries if s["status"] != "ok"]

    @property
    def pairs(self) -> int:
        """Pairs analysed by this run (not the skipped videos' nor the reused chunks')."""
        done = set(self.computed)
        total = sum(s["pairs"] or 0 for s in self.summaries if s["video"] in done)
        return max(0, total - self.pairs_reused)


def run(
    inputs: Sequence[str | Path],
    options: AnalysisOptions | None = None,
    *,
    out: str | Path,
    scheduler: str | Any | None = None,
    workers: int | None = None,
    chunk_seconds: float | None = None,
    progress: Callable[[Progress], None] | None = None,
    on_dashboard: Callable[[str], None] | None = None,
    on_notice: Callable[[str], None] | None = None,
    **kwargs: Any,
) -> BatchResult:
    """Analyse many videos on Dask into a Parquet dataset; resumable.

    Parameters
    ----------
    inputs : sequence of str or Path
        Files, folders (recursive), globs and manifest CSVs (see :func:`find_inputs`).
    out : path
        The dataset folder (created). Running again with the same inputs and options
        skips the complete videos and redoes the rest.
    scheduler : str or distributed.Client, optional
        ``tcp://host:8786`` of a running cluster (or a Client). Default: a
        ``LocalCluster`` of ``workers`` single-threaded processes, closed at the end.
        Inputs and ``out`` must be at the same paths on every worker.
    workers : int, optional
        Worker processes of the local cluster (default: one per core).
    chunk_seconds : float, optional
        Split each video into time chunks at least this long, analysed in parallel
        and stitched (the result equals one pass). Default: one task per video.
        A video with objects on (the default) or counting lines is one chunk all the
        same (``BatchResult.one_pass``): tracks cannot span chunks.
    options : AnalysisOptions, optional
        How every video is analysed (as for :func:`flowdir.video.analyze_video`);
        ``fps`` is the frame rate of image sequences, ``alert_after`` and
        ``hysteresis`` also apply to the ``expect`` cells of manifests. A manifest's
        cells override the options per video.
    progress : callable, optional
        Called with a :class:`Progress` as tasks finish and about twice a second.
    on_dashboard : callable, optional
        Called with the Dask dashboard's address once the cluster is up.
    on_notice : callable, optional
        Called with a line worth telling the user (a stale lock taken over);
        default: a ``UserWarning``.
    **kwargs
        Option fields that build or replace those of ``options`` (``method="fast"``,
        ``regions=…``); any other keyword is a parameter of the flow method.

    Returns
    -------
    BatchResult
        A video that cannot be read, or breaks off, has ``status="error"`` and the
        reason in ``error``; the others are unaffected.

    Raises
    ------
    FlowdirError
        A bad option or input, or ``out`` in use by another run (see :class:`OutputBusy`).

    Examples
    --------
    ::

        res = run(["clips/"], out="dataset", method="fast", chunk_seconds=60)
        read("dataset", "summary").to_pylist()  # one dict per video
    """
    t0 = time.perf_counter()
    opts = resolve(options, kwargs)  # a bad option is an error here, not 100 failed videos
    if chunk_seconds is not None and not (chunk_seconds > 0 and math.isfinite(chunk_seconds)):
        raise FlowdirError(f"chunk_seconds must be > 0; got {chunk_seconds!r}")
    if workers is not None and (scheduler is not None or workers < 1):
        raise FlowdirError(
            "--workers is for the local cluster (≥ 1); a --scheduler's cluster has its own"
        )
    out_ = Path(out).resolve()
    if out_.exists() and not out_.is_dir():
        raise FlowdirError(f"{out}: exists and is not a folder")
    # Every video's keywords for analyze_video: the option fields (fps is the image
    # folders' own, pair workers are one per task) and the method's parameters.
    common = {
        **{f: getattr(opts, f) for f in FIELDS if f not in ("fps", "params", "workers")},
        **opts.params,
    }
    if isinstance(inputs, str | Path):
        inputs = [inputs]
    found = find_inputs(
        inputs, fps=opts.fps, alert_after=opts.alert_after, hysteresis=opts.hysteresis
    )
    if not found:
        raise FlowdirError("no inputs given")
    jobs, seen = [], set()
    for path, opts in found:
        job = Job.make(path, {**common, **opts})
        if job.video not in seen:
            seen.add(job.video)
            jobs.append(job)
    out_.mkdir(parents=True, exist_ok=True)
    notice = on_notice or (lambda msg: warnings.warn(msg, UserWarning, stacklevel=3))
    with _locked(out_, notice):
        existing = _existing(out_)
        by_path = {j.path: j.video for j in jobs}
        for vid, s in existing.items():  # the same file, changed since: drop its old results
            if s.get("path") in by_path and by_path[s["path"]] != vid:
                _remove(out_, vid)
                shutil.rmtree(out_ / "_work" / vid, ignore_errors=True)
        summaries: dict[str, dict[str, Any]] = {}
        todo = []
        for job in jobs:
            s = existing.get(job.video)
            if s and s.get("status") == "ok" and s.get("fingerprint") == job.fingerprint:
                summaries[job.video] = s
            else:
                todo.append(job)
        result = BatchResult(out_, [], skipped=[j.video for j in jobs if j.video in summaries])
        if todo:
            _compute(
                todo,
                out_,
                summaries,
                result,
                scheduler=scheduler,
                workers=workers,
                chunk_seconds=chunk_seconds,
                progress=progress,
                on_dashboard=on_dashboard,
            )
        try:
            (out_ / "_work").rmdir()  # only when empty: nothing left in progress
        except OSError:
            pass
    result.summaries = [summaries[j.video] for j in jobs]
    result.seconds = time.perf_counter() - t0
    return result


def _client(scheduler: Any, workers: int | None) -> tuple[Any, Any]:
    """(client, cluster to close or None)."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise FlowdirError(
            "batch needs Dask: pip install 'flowdir[batch]' (dask[distributed])"
        ) from None

    if scheduler is not None and not isinstance(scheduler, str):
        return scheduler, None
    if scheduler is not None:
        try:
            return Client(scheduler, timeout="20s", set_as_default=False), None
        except OSError as exc:
            raise FlowdirError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    n = workers or len(os.sched_getaffinity(0))
    with warnings.catch_warnings():  # "port 8787 is in use": it takes another, in the link
        warnings.simplefilter("ignore", UserWarning)
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            silence_logs=logging.ERROR,
            preload=["flowdir.batch.tasks"],  # workers ignore Ctrl-C: this process stops them
        )
    return Client(cluster, set_as_default=False), cluster


def _compute(
    todo: list[Job],
    out: Path,
    summaries: dict[str, dict[str, Any]],
    result: BatchResult,
    *,
    scheduler: Any,
    workers: int | None,
    chunk_seconds: float | None,
    progress: Callable[[Progress], None] | None,
    on_dashboard: Callable[[str], None] | None,
) -> None:
    from distributed import as_completed

    client, cluster = _client(scheduler, workers)
    own_client = scheduler is None or isinstance(scheduler, str)
    token = uuid.uuid4().hex[:8]
    live: dict[tuple[str, int], int] = {}  # pairs done per chunk, from the workers' reports

    def on_event(event: tuple[float, dict[str, Any]]) -> None:
        msg = event[1]
        key = (msg["video"], msg["chunk"])
        live[key] = max(live.get(key, 0), msg["pairs"])

    futures: dict[Any, tuple[str, Job]] = {}
    try:
        result.dashboard = client.dashboard_link
        if on_dashboard is not None and result.dashboard:
            on_dashboard(result.dashboard)
        client.subscribe_topic(TOPIC, on_event)
        probes = client.map(_probe, todo, key=[f"probe-{j.video}-{token}" for j in todo])
        pairs_total = 0
        readable = 0  # the progress counts the videos that can be read, not all inputs
        for job, fut in zip(todo, probes, strict=True):
            try:
                probe = fut.result()
            except Exception as exc:  # e.g. KilledWorker: opening it killed workers
                probe = {"error": f"{job.path}: cannot be opened ({type(exc).__name__}: {exc})"}
            if probe.get("error"):
                summaries[job.video] = _fail(out, job, probe["error"])
                continue
            readable += 1
            step = int(job.options.get("step", 1))
            if probe.get("frames"):
                pairs_total += max(0, (probe["frames"] - 1) // step)
            elif probe.get("duration") and probe.get("fps"):
                pairs_total += int(probe["duration"] * probe["fps"] / step)
            plan = _plan(job, probe, chunk_seconds)
            if chunk_seconds and one_pass(job):
                result.one_pass.append(job.video)
            work = str(_workdir(out, job, plan))
            chunks = [
                client.submit(
                    _chunk_task, job, k, a, b, work, str(out), key=f"chunk-{job.video}-{k}-{token}"
                )
                for k, (a, b) in enumerate(plan)
            ]
            fin = client.submit(
                _finish_task, job, work, str(out), *chunks, key=f"finish-{job.video}-{token}"
            )
            futures.update((c, ("chunk", job)) for c in chunks)
            futures[fin] = ("finish", job)
        result.computed = [j.video for j in todo]
        done = 0
        reused: set[str] = set()
        finished_pairs: dict[tuple[str, int], int] = {}

        def report() -> None:
            if progress is not None:
                pairs = sum({**live, **finished_pairs}.values())
                progress(Progress(done, readable, pairs, pairs_total or None))

        report()
        ac = as_completed(list(futures), loop=client.loop, raise_errors=False)
        while not ac.is_empty():
            batch = ac.next_batch(block=False)
            if not batch:
                time.sleep(0.25)
                report()
                continue
            for fut in batch:
                kind, job = futures.pop(fut)
                if kind == "chunk":
                    if fut.status == "finished":
                        meta = fut.result()
                        if meta.get("reused"):
                            result.chunks_reused += 1
                            result.pairs_reused += meta.get("pairs", 0)
                            reused.add(job.video)
                        result.chunks_run += not (meta.get("reused") or meta.get("done"))
                        finished_pairs[(job.video, meta["k"])] = meta.get("pairs", 0)
                    continue
                done += 1
                if fut.status == "finished":
                    summaries[job.video] = fut.result()
                else:  # a task whose workers kept dying (KilledWorker), or a bug
                    exc = fut.exception()
                    summaries[job.video] = _fail(
                        out, job, f"{job.path}: the task failed ({type(exc).__name__}: {exc})"
                    )
                fut.release()
            report()
        result.resumed = [j.video for j in todo if j.video in reused]
    except BaseException as exc:
        # Ctrl-C (or an error here): stop what is still queued or running, so no video
        # is finished behind the user's back; finished chunks stay for the next run.
        if isinstance(exc, KeyboardInterrupt):
            _silence_shutdown(client, cluster is not None)
        with contextlib.suppress(Exception):
            client.cancel(list(futures), force=True)
        raise
    finally:
        try:
            client.unsubscribe_topic(TOPIC)
        except Exception:
            pass
        if own_client:
            with contextlib.suppress(Exception):
                client.close()
        if cluster is not None:
            with contextlib.suppress(Exception):
                cluster.close()


def _silence_shutdown(client: Any, local: bool) -> None:
    """After Ctrl-C: the cluster's shutdown logs (tasks cancelled, workers closed,
    comms broken) say nothing the user can act on; only the CLI's one line should show.

    Silences distributed's loggers here and, for the local cluster (whose worker
    processes share this terminal), the workers' stderr.
    """
    for name in ("distributed", "tornado", "asyncio", "bokeh"):
        lg = logging.getLogger(name)
        lg.setLevel(logging.CRITICAL + 1)
        for h in lg.handlers:
            h.setLevel(logging.CRITICAL + 1)
    if local:
        with contextlib.suppress(BaseException):
            client.run(_mute_stderr, wait=True, on_error="ignore")


def _mute_stderr() -> None:
    """On a worker: send its stderr (file descriptor 2) to /dev/null."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    os.close(devnull)


def _fail(out: Path, job: Job, message: str) -> dict[str, Any]:
    """Record a video that failed before (or outside) its tasks could write it.

    A video another run (or a twin of its task) finished ok with the same options
    keeps that result: an error seen here does not replace it.
    """
    done = _done(out, job)
    if done is not None:
        return done
    s = _summarize(job, [], [])
    s.update(status="error", error=message, chunks=0, seconds=0.0)
    _remove(out, job.video)
    _write(out, "summary", job.video, [s], SUMMARY_COLUMNS, _metadata(job))
    return {"video": job.video, **s}


# --- the output folder's lock ------------------------------------------------------------

LOCK_NAME = ".flowdir-batch.lock"


class OutputBusy(FlowdirError):
    """``out`` is in use by another run (its lock file names it)."""


def _holder(text: str) -> dict[str, Any]:
    try:
        h = json.loads(text)
    except ValueError:
        return {}
    return h if isinstance(h, dict) else {}


def _describe(h: dict[str, Any]) -> str:
    bits = []
    if h.get("pid"):
        bits.append(f"pid {h['pid']}")
    if h.get("host"):
        bits.append(f"on {h['host']}")
    if h.get("started"):
        bits.append(f"since {h['started']}")
    return " ".join(bits)


def _alive(pid: Any) -> bool:
    try:
        os.kill(int(pid), 0)
    except (OSError, ValueError, TypeError) as exc:
        return isinstance(exc, PermissionError)
    return True


@contextlib.contextmanager
def _locked(out: Path, notice: Callable[[str], None]):
    """Hold ``out/.flowdir-batch.lock`` (``fcntl.flock``) for the run.

    A second run on the same folder raises :class:`OutputBusy` naming the holder
    (pid, host, start time, from the file). A record left by a run that died on this
    host is taken over, with a ``notice``. The record also guards where flock is not
    honoured (some network file systems): one naming another host is refused too.
    """
    import fcntl

    path = out / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise FlowdirError(f"{out}: cannot create the lock file ({exc.strerror})") from None
    f = os.fdopen(fd, "r+", encoding="utf-8")
    try:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise FlowdirError(f"{path}: cannot lock ({exc.strerror})") from None
            who = _describe(_holder(f.read()))
            raise OutputBusy(
                f"{out}: in use by another flowdir batch run"
                + (f" ({who})" if who else "")
                + "; wait for it or give another --out"
            ) from None
        host = socket.gethostname()
        old = _holder(f.read())
        if old.get("pid"):
            if old.get("host") not in (None, host):
                raise OutputBusy(
                    f"{out}: the lock file names a run on another host ({_describe(old)}); "
                    f"if that run is over, delete {path}"
                )
            # flock succeeded, so on this host that run no longer holds it (a live pid
            # is a recycled one, or a process that closed the file)
            state = "not holding it" if _alive(old["pid"]) else "no longer running"
            notice(f"flowdir: took over the stale lock of {out} (run {_describe(old)}, {state})")
        me = {
            "pid": os.getpid(),
            "host": host,
            "started": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        }
        f.seek(0)
        f.truncate()
        f.write(json.dumps(me) + "\n")
        f.flush()
        try:
            yield me
        finally:
            with contextlib.suppress(OSError):
                f.seek(0)
                f.truncate()  # a clean end leaves no record: the next run takes it quietly
                f.flush()
    finally:
        f.close()  # releases the flock
