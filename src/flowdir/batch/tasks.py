"""The tasks that run on the Dask workers: probe a video, analyse a time chunk, finish a
video (stitch its chunks, replay, write its tables); each idempotent."""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

from .._results import write_rows
from ..motion import FlowdirError
from ..video import EVENT_COLUMNS, ROW_COLUMNS
from .plan import Job
from .store import (
    COUNT_FILE_COLUMNS,
    OBJECT_FILE_COLUMNS,
    ROW_FILE_COLUMNS,
    SUMMARY_COLUMNS,
    _done,
    _metadata,
    _remove,
    _write,
)

#: Dask event topic: chunk tasks log ``{"video", "chunk", "pairs"}`` as they go and
#: ``{"start": True, "pid"}`` when they begin computing (``client.get_events(TOPIC)``).
TOPIC = "flowdir-batch"


def dask_setup(worker: Any) -> None:
    """Worker preload of the local cluster (``preload=["flowdir.batch.tasks"]``).

    Ctrl-C in a terminal reaches every process of its group, the worker processes
    too: each would print a KeyboardInterrupt traceback while the command shuts the
    cluster down anyway. They ignore SIGINT; the command stops them.
    """
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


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
    # tracks and line counts (such a video is one chunk: plan.one_pass) go to files
    # beside the chunk's, written before it: a chunk file on disk means they are too
    path.parent.mkdir(parents=True, exist_ok=True)
    files = {}
    if options.get("objects", True):
        files["objects_out"] = path.with_name(f"objects-{k:05d}.parquet")
    if options.get("lines"):
        files["counts_out"] = path.with_name(f"counts-{k:05d}.parquet")
    t0 = time.perf_counter()
    try:
        # one pair at a time: the cluster runs one such process per core
        res = analyze_video(
            job.path,
            keep_rows=True,
            progress=progress,
            m_per_px=m_per_px,
            workers=1,
            **files,
            **options,
        )
    except FlowdirError as exc:
        return {"k": k, "error": str(exc)}
    except Exception as exc:
        return {"k": k, "error": f"{job.path}: {type(exc).__name__}: {exc}"}
    seconds = time.perf_counter() - t0
    pairs = res.summary["pairs"]
    s = res.summary
    write_rows(
        path,
        res.rows,
        columns=ROW_COLUMNS,
        metadata={
            "flowdir.pairs": str(pairs),
            "flowdir.problem": res.problem or "",
            "flowdir.seconds": repr(seconds),
            # what the rows do not hold: the summary's still time, lines and tracks
            "flowdir.still_s": repr(float(s.get("still_s") or 0.0)),
            "flowdir.lines": json.dumps(_lines(s)),
            "flowdir.tracks": str(len(s.get("tracks") or [])),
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
    if done is not None:  # another run (or a first run of this task) finished it
        return done
    rows: list[dict[str, Any]] = []
    objects: list[dict[str, Any]] | None = None
    counts: list[dict[str, Any]] | None = None
    extra: list[dict[bytes, bytes]] = []
    errors = []
    offset = 0
    for c in sorted(chunks, key=lambda c: c["k"]):
        if c.get("error"):
            errors.append(c["error"])
            continue
        if c.get("done"):  # the chunk task found the video finished by another run
            done = _done(out_, job)
            if done is not None:
                return done
            raise FlowdirError(f"{job.path}: chunk {c['k']} was skipped but the video is not done")
        if c.get("problem"):
            errors.append(c["problem"])
        try:
            table = pq.read_table(Path(workdir) / f"chunk-{c['k']:05d}.parquet")
            part = table.to_pylist()
            extra.append(table.schema.metadata or {})
            # objects and counts: only a one-chunk video has them (plan.one_pass)
            obj = Path(workdir) / f"objects-{c['k']:05d}.parquet"
            if obj.exists():
                objects = [
                    {**r, "path": job.path, "pair": r["pair"] + offset}
                    for r in pq.read_table(obj).to_pylist()
                ]
            cnt = Path(workdir) / f"counts-{c['k']:05d}.parquet"
            if cnt.exists():
                counts = pq.read_table(cnt).to_pylist()
        except FileNotFoundError:
            # a twin of this task (Dask ran it twice, or another run on the same OUT)
            # finished the video and removed the chunks: its result stands
            done = _done(out_, job)
            if done is not None:
                return done
            raise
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
        min_area=o.get("min_area"),
        min_speed=o.get("min_speed"),
    )
    summary = _summarize(job, rows, events)
    if rows:
        summary.update(_objects_summary(extra, job))
    summary.update(
        status="error" if errors else "ok",
        error="; ".join(dict.fromkeys(errors)) or None,
        chunks=len(chunks),
        seconds=sum(c.get("seconds", 0.0) for c in chunks),
    )
    done = _done(out_, job)
    if done is not None:  # finished by a twin while this one stitched: keep that
        return done
    meta = _metadata(job, summary["speed_unit"])
    # Every file is replaced by rename, never appended, so a twin writing the same
    # video at the same time leaves whole files; the summary (the completion
    # marker) goes first while its files change, and is written last.
    _remove(out_, job.video, ("summary",))
    if rows:
        _write(out_, "rows", job.video, rows, ROW_FILE_COLUMNS, meta)
    else:
        _remove(out_, job.video, ("rows",))
    _write(out_, "events", job.video, events, EVENT_COLUMNS, meta)
    for table, got, cols in (
        ("objects", objects, OBJECT_FILE_COLUMNS),
        ("counts", counts, COUNT_FILE_COLUMNS),
    ):
        if got is not None:
            _write(out_, table, job.video, got, cols, meta)
        else:  # not asked for (now): no table from earlier options either
            _remove(out_, job.video, (table,))
    _write(out_, "summary", job.video, [summary], SUMMARY_COLUMNS, meta)
    # only this plan's chunks: another run's (another chunk plan) are its own
    shutil.rmtree(workdir, ignore_errors=True)
    try:
        Path(workdir).parent.rmdir()  # the video's work folder, once empty
    except OSError:
        pass
    return {"video": job.video, **summary}


def _lines(s: dict[str, Any]) -> list[dict[str, Any]]:
    """The summary's lines with each heading's flux (px²/s) beside its count."""
    flux = {f["name"]: f["headings"] for f in s.get("flux") or []}
    out = []
    for ln in s.get("lines") or []:
        fl = flux.get(ln["name"]) or [{}] * len(ln["crossings"])
        out.append(
            {
                **ln,
                "crossings": [
                    {**c, "flux_px2_s": f.get("px2_per_s")}
                    for c, f in zip(ln["crossings"], fl, strict=False)
                ],
            }
        )
    return out


def _objects_summary(metas: list[dict[bytes, bytes]], job: Job) -> dict[str, Any]:
    """still_s (summed over chunks), tracks, crossings and lines (JSON text) from the
    chunks' metadata; tracks and lines only where the video was one chunk."""
    still = sum(float(m.get(b"flowdir.still_s", b"0")) for m in metas)
    objects_on = bool(job.options.get("objects", True))
    one = len(metas) == 1
    lines = json.loads(metas[0].get(b"flowdir.lines", b"[]")) if one else []
    return {
        "still_s": still,
        "tracks": int(metas[0].get(b"flowdir.tracks", b"0")) if one and objects_on else None,
        "crossings": sum(c["count"] for ln in lines for c in ln["crossings"])
        if lines and objects_on
        else None,
        "lines": json.dumps(lines) if lines else None,
    }


def _summarize(job: Job, rows: list[dict[str, Any]], events: list[dict[str, Any]]) -> dict:
    """The video's summary from its stitched rows: the same
    :func:`~flowdir.video.results.summarize_rows` as one :func:`~flowdir.video.analyze_video`
    pass, flat for the summary table (sectors as ``sector_*`` columns; modes, camera and
    warnings as JSON text)."""
    from ..video.results import summarize_rows

    o = job.options
    frame = [r for r in rows if r["scope"] == "frame"]
    s = summarize_rows(
        frame,
        reference=o.get("reference", "right-ccw"),
        speed_unit=frame[0]["speed_unit"] if frame else "px/s",
        events=[e for e in events if e["scope"] == "frame"],
    )
    s["alerts"] = len(events)
    m = o.get("m_per_px")
    sectors = s.pop("sectors")
    s.update({f"sector_{k}": v for k, v in sectors.items()})
    for key in ("modes", "camera", "warnings"):  # nested: JSON text, as the lines are
        s[key] = json.dumps(s[key])
    s.update(
        path=job.path,
        method=str(o.get("method", "fast")),
        speed_m_s=None if m is None else s["speed"] * m,
        speed_km_h=None if m is None else s["speed"] * m * 3.6,
        fingerprint=job.fingerprint,
    )
    s.update(tracks=None, crossings=None, lines=None)  # from the chunks
    if not frame:  # nothing analysed: no statistics (null, not 0, so averages stay right)
        s.update({k: None for k in _NO_STATS})
    return s


#: The summary's statistics, null for a video of which no pair was analysed.
_NO_STATS = (
    "duration_s",
    "dominant_direction_deg",
    "compass",
    "coherence",
    "speed",
    "speed_p90",
    "moving_share",
    "still_s",
    "alerts",
    "tracks",
    "crossings",
    "lines",
    "speed_m_s",
    "speed_km_h",
    *(f"sector_{k}" for k in ("N", "NE", "E", "SE", "S", "SW", "W", "NW")),
)
