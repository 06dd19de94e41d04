"""The run: find the inputs, skip the complete videos, hand the rest to a Dask client
(a local cluster or an existing one) and follow the tasks to a :class:`BatchResult`."""

from __future__ import annotations

import logging
import math
import os
import shutil
import time
import uuid
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..field import Region
from ..motion import FlowdirError
from ..video import Expectation
from .inputs import find_inputs
from .plan import Job, _plan
from .store import SUMMARY_COLUMNS, _existing, _remove, _workdir, _write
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
    ``computed``/``skipped``: video ids analysed now / found complete; ``chunks_run``
    and ``chunks_reused``: chunk tasks that computed / found their file from before.
    """

    out: Path
    summaries: list[dict[str, Any]]
    computed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    chunks_run: int = 0
    chunks_reused: int = 0
    dashboard: str | None = None
    seconds: float = 0.0

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [s for s in self.summaries if s["status"] != "ok"]

    @property
    def pairs(self) -> int:
        """Pairs analysed by this run (not counting the skipped videos)."""
        done = set(self.computed)
        return sum(s["pairs"] for s in self.summaries if s["video"] in done)


def run(
    inputs: Sequence[str | Path],
    *,
    out: str | Path,
    scheduler: str | Any | None = None,
    workers: int | None = None,
    chunk_seconds: float | None = None,
    method: str = "fast",
    reference: str = "right-ccw",
    regions: Sequence[Region] = (),
    grid: tuple[int, int] | None = None,
    expect: Expectation | dict[str, Expectation] | None = None,
    alert_after: float = 0.5,
    hysteresis: float = 5.0,
    camera: str | None = "affine",
    compensate: bool = False,
    smooth: int = 5,
    step: int = 1,
    scale: float | None = None,
    fps: float | None = None,
    m_per_px: float | None = None,
    progress: Callable[[Progress], None] | None = None,
    on_dashboard: Callable[[str], None] | None = None,
    **params: Any,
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
    method, reference, regions, grid, expect, camera, compensate, smooth, step, scale, fps
        As for :func:`flowdir.video.track`; ``fps`` is the frame rate of image
        sequences. A manifest's cells override them per video.
    alert_after, hysteresis : float
        Seconds and degrees for the ``expect`` cells of manifests.
    m_per_px : float, optional
        Metres per pixel: adds m/s and km/h.
    progress : callable, optional
        Called with a :class:`Progress` as tasks finish and about twice a second.
    on_dashboard : callable, optional
        Called with the Dask dashboard's address once the cluster is up.
    **params
        Parameters of the flow method.

    Returns
    -------
    BatchResult
        A video that cannot be read, or breaks off, has ``status="error"`` and the
        reason in ``error``; the others are unaffected.

    Examples
    --------
    ::

        res = run(["clips/"], out="dataset", method="fast", chunk_seconds=60)
        read("dataset", "summary").to_pylist()  # one dict per video
    """
    from .. import estimators

    t0 = time.perf_counter()
    estimators.get_method(method)  # an unknown method is a command-line error, not 100 failures
    if chunk_seconds is not None and not (chunk_seconds > 0 and math.isfinite(chunk_seconds)):
        raise FlowdirError(f"chunk_seconds must be > 0; got {chunk_seconds!r}")
    if workers is not None and (scheduler is not None or workers < 1):
        raise FlowdirError(
            "--workers is for the local cluster (≥ 1); a --scheduler's cluster has its own"
        )
    if fps is not None:
        from .. import motion

        motion.resolve_dt(fps=fps)
    out_ = Path(out).resolve()
    if out_.exists() and not out_.is_dir():
        raise FlowdirError(f"{out}: exists and is not a folder")
    common = dict(
        method=method,
        reference=reference,
        regions=tuple(regions),
        grid=grid,
        expect=expect,
        camera=camera,
        compensate=compensate,
        smooth=smooth,
        step=step,
        scale=scale,
        m_per_px=m_per_px,
        **params,
    )
    if isinstance(inputs, str | Path):
        inputs = [inputs]
    found = find_inputs(inputs, fps=fps, alert_after=alert_after, hysteresis=hysteresis)
    if not found:
        raise FlowdirError("no inputs given")
    jobs, seen = [], set()
    for path, opts in found:
        job = Job.make(path, {**common, **opts})
        if job.video not in seen:
            seen.add(job.video)
            jobs.append(job)
    out_.mkdir(parents=True, exist_ok=True)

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
            n_workers=n, threads_per_worker=1, processes=True, silence_logs=logging.ERROR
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
        for job, fut in zip(todo, probes, strict=True):
            try:
                probe = fut.result()
            except Exception as exc:  # e.g. KilledWorker: opening it killed workers
                probe = {"error": f"{job.path}: cannot be opened ({type(exc).__name__}: {exc})"}
            if probe.get("error"):
                summaries[job.video] = _fail(out, job, probe["error"])
                continue
            step = int(job.options.get("step", 1))
            if probe.get("frames"):
                pairs_total += max(0, (probe["frames"] - 1) // step)
            elif probe.get("duration") and probe.get("fps"):
                pairs_total += int(probe["duration"] * probe["fps"] / step)
            plan = _plan(job, probe, chunk_seconds)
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
        done = len(todo) - sum(kind == "finish" for kind, _ in futures.values())
        finished_pairs: dict[tuple[str, int], int] = {}

        def report() -> None:
            if progress is not None:
                pairs = sum({**live, **finished_pairs}.values())
                progress(Progress(done, len(todo), pairs, pairs_total or None))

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
                        result.chunks_reused += bool(meta.get("reused"))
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
    except BaseException:
        # Ctrl-C (or an error here): stop what is still queued or running, so no video
        # is finished behind the user's back; finished chunks stay for the next run.
        client.cancel(list(futures), force=True)
        raise
    finally:
        try:
            client.unsubscribe_topic(TOPIC)
        except Exception:
            pass
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()


def _fail(out: Path, job: Job, message: str) -> dict[str, Any]:
    """Record a video that failed before (or outside) its tasks could write it."""
    s = _summarize(job, [], [])
    s.update(status="error", error=message, chunks=0, seconds=0.0)
    _remove(out, job.video)
    _write(out, "summary", job.video, [s], SUMMARY_COLUMNS)
    return {"video": job.video, **s}
