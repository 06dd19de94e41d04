"""The tasks that run on the Dask workers: probe a video, analyse a time chunk, finish a
video (stitch its chunks, replay, write its tables); each idempotent."""

from __future__ import annotations

import math
import os
import shutil
import time
from pathlib import Path
from typing import Any

from .._results import write_rows
from ..motion import FlowdirError
from ..video import EVENT_COLUMNS, ROW_COLUMNS
from .plan import Job
from .store import ROW_FILE_COLUMNS, SUMMARY_COLUMNS, _done, _remove, _write

#: Dask event topic: chunk tasks log ``{"video", "chunk", "pairs"}`` as they go and
#: ``{"start": True, "pid"}`` when they begin computing (``client.get_events(TOPIC)``).
TOPIC = "flowdir-batch"


def _report(msg: dict[str, Any]) -> None:
    try:
        from distributed import get_worker

        get_worker().log_event(TOPIC, msg)
    except (ImportError, ValueError):
        pass  # not on a worker (called directly)


def _probe(job: Job) -> dict[str, Any]:
    """What the chunk plan needs: frame rate, duration and frame count; or the error."""
    from ..video import open_source

    o = job.options
    try:
        src = open_source(
            job.path,
            fps=o.get("fps"),
            start=o.get("start"),
            end=o.get("end"),
            step=o.get("step", 1),
            scale=o.get("scale"),
        )
    except FlowdirError as exc:
        return {"error": str(exc)}
    except Exception as exc:  # any unreadable input is that input's error, not the batch's
        return {"error": f"{job.path}: {type(exc).__name__}: {exc}"}
    info = src.info
    return {"fps": info.fps, "duration": info.duration, "frames": info.frames}


def _chunk_task(
    job: Job, k: int, start: float | None, end: float | None, workdir: str, out: str
) -> dict[str, Any]:
    """Analyse one time chunk into ``workdir/chunk-k.parquet``; idempotent."""
    import cv2
    import pyarrow.parquet as pq

    from ..video import analyze_video, keep_freed_memory

    cv2.setNumThreads(1)  # one process per core: OpenCV's own threads would oversubscribe
    keep_freed_memory()
    if _done(Path(out), job):
        return {"k": k, "done": True}
    path = Path(workdir) / f"chunk-{k:05d}.parquet"
    if path.exists():  # finished before (a resumed run, or a retry after the result was lost)
        meta = pq.read_schema(path).metadata or {}
        return {
            "k": k,
            "reused": True,
            "pairs": int(meta.get(b"flowdir.pairs", b"0")),
            "problem": meta.get(b"flowdir.problem", b"").decode() or None,
            "seconds": float(meta.get(b"flowdir.seconds", b"0")),
        }
    _report({"video": job.video, "chunk": k, "start": True, "pid": os.getpid(), "pairs": 0})
    last = [0.0]

    def progress(done: int, _total: int | None) -> None:
        now = time.monotonic()
        if now - last[0] > 0.5:
            last[0] = now
            _report({"video": job.video, "chunk": k, "pairs": done})

    options = dict(job.options)
    m_per_px = options.pop("m_per_px", None)
    options.update(start=start, end=end)
    t0 = time.perf_counter()
    try:
        # one pair at a time: the cluster runs one such process per core
        res = analyze_video(
            job.path, keep_rows=True, progress=progress, m_per_px=m_per_px, workers=1, **options
        )
    except FlowdirError as exc:
        return {"k": k, "error": str(exc)}
    except Exception as exc:
        return {"k": k, "error": f"{job.path}: {type(exc).__name__}: {exc}"}
    seconds = time.perf_counter() - t0
    pairs = res.summary["pairs"]
    path.parent.mkdir(parents=True, exist_ok=True)
    write_rows(
        path,
        res.rows,
        columns=ROW_COLUMNS,
        metadata={
            "flowdir.pairs": str(pairs),
            "flowdir.problem": res.problem or "",
            "flowdir.seconds": repr(seconds),
        },
    )
    _report({"video": job.video, "chunk": k, "pairs": pairs})
    return {"k": k, "pairs": pairs, "problem": res.problem, "seconds": seconds}


def _finish_task(job: Job, workdir: str, out: str, *chunks: dict[str, Any]) -> dict[str, Any]:
    """Stitch a video's chunks, replay the time-dependent values, write its tables."""
    import pyarrow.parquet as pq

    from .. import video

    out_ = Path(out)
    done = _done(out_, job)
    if done is not None:
        return done
    rows: list[dict[str, Any]] = []
    errors = []
    offset = 0
    for c in sorted(chunks, key=lambda c: c["k"]):
        if c.get("error"):
            errors.append(c["error"])
            continue
        if c.get("problem"):
            errors.append(c["problem"])
        part = pq.read_table(Path(workdir) / f"chunk-{c['k']:05d}.parquet").to_pylist()
        rows += [{**r, "pair": r["pair"] + offset, "path": job.path} for r in part]
        offset += len({r["pair"] for r in part})
    o = job.options
    expect = o.get("expect")
    reference = o.get("reference", "right-ccw")
    rows, events = video.replay(
        rows,
        expect=expect,
        smooth=o.get("smooth", 5),
        reference=reference,
        compensate=o.get("compensate", False),
    )
    summary = _summarize(job, rows, events)
    summary.update(
        status="error" if errors else "ok",
        error="; ".join(dict.fromkeys(errors)) or None,
        chunks=len(chunks),
        seconds=sum(c.get("seconds", 0.0) for c in chunks),
    )
    _remove(out_, job.video, ("summary",))  # no longer complete while its files change
    if rows:
        _write(out_, "rows", job.video, rows, ROW_FILE_COLUMNS)
    else:
        _remove(out_, job.video, ("rows",))
    _write(out_, "events", job.video, events, EVENT_COLUMNS)
    _write(out_, "summary", job.video, [summary], SUMMARY_COLUMNS)
    shutil.rmtree(out_ / "_work" / job.video, ignore_errors=True)
    return {"video": job.video, **summary}


def _summarize(job: Job, rows: list[dict[str, Any]], events: list[dict[str, Any]]) -> dict:
    from .. import video

    def nan(v: Any) -> float:
        return math.nan if v is None else float(v)

    o = job.options
    frame = [r for r in rows if r["scope"] == "frame"]
    s = video.summarize(
        [r["t"] for r in frame],
        [r["dt"] for r in frame],
        [nan(r["direction_deg"]) for r in frame],
        [r["speed"] for r in frame],
        reference=o.get("reference", "right-ccw"),
        speed_unit=frame[0]["speed_unit"] if frame else "px/s",
        events=[e for e in events if e["scope"] == "frame"],  # type: ignore[misc]
    )
    s["alerts"] = len(events)
    m = o.get("m_per_px")
    sectors = s.pop("sectors")
    s.update({f"sector_{k}": v for k, v in sectors.items()})
    s.update(
        path=job.path,
        method=str(o.get("method", "fast")),
        speed_m_s=None if m is None else s["speed"] * m,
        speed_km_h=None if m is None else s["speed"] * m * 3.6,
        fingerprint=job.fingerprint,
    )
    return s
