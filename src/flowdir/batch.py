"""Many videos, and long videos in time chunks, analysed on a Dask cluster.

:func:`run` finds the inputs (files, folders, globs, manifest CSVs), gives each a
stable id, and hands the work to ``dask.distributed``: a ``LocalCluster`` with one
single-threaded worker process per core by default, or an existing cluster by its
scheduler address. Dask does all the scheduling, retries and rescheduling; this
module only makes every task idempotent:

* a **chunk task** analyses the pairs whose first frame lies in ``[start, end)`` of
  one video (:func:`flowdir.video.analyze_video` with ``start``/``end``) and writes
  them to ``_work/<video>/<plan>/chunk-NNNNN.parquet`` under a temporary name, then
  renames it; if that file is already there it just reads back its size;
* a **finish task** stitches a video's chunks in order (renumbering ``pair`` and
  recomputing smoothing, alerts and events with :func:`flowdir.video.replay`, so the
  result equals one pass), then writes ``rows/``, ``events/`` and last
  ``summary/video=<id>/part-0.parquet``, each atomically. The summary file is the
  video's completion marker: a video whose summary says ``ok`` with the same
  options fingerprint is skipped by the next run.

A worker that dies mid-task costs a retry of that task (Dask reschedules it; the
same inputs give the same file names), and a run stopped by Ctrl-C or a crash
resumes where it was: finished videos are skipped, finished chunks reused.

The dataset (see docs/batch.md)::

    OUT/rows/video=<id>/part-0.parquet      per-pair rows: path + ROW_COLUMNS
    OUT/events/video=<id>/part-0.parquet    alerts: EVENT_COLUMNS
    OUT/summary/video=<id>/part-0.parquet   one row: SUMMARY_COLUMNS
    OUT/_work/…                             chunks in progress (removed when done)

Read a table with :func:`read` (or ``pyarrow.dataset`` with hive partitioning).
"""

from __future__ import annotations

import csv
import glob as globlib
import hashlib
import logging
import math
import os
import re
import shutil
import time
import uuid
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ._results import write_rows
from .field import Region
from .motion import FlowdirError
from .video import EVENT_COLUMNS, IMAGE_EXTENSIONS, ROW_COLUMNS, Expectation, parse_expect

__all__ = [
    "MANIFEST_COLUMNS",
    "SUMMARY_COLUMNS",
    "TOPIC",
    "VIDEO_EXTENSIONS",
    "BatchResult",
    "Job",
    "Progress",
    "find_inputs",
    "read",
    "run",
    "video_id",
]

#: Files a folder or glob contributes as videos (an explicitly named file may have any name).
VIDEO_EXTENSIONS = (
    ".mp4",
    ".m4v",
    ".mov",
    ".mkv",
    ".webm",
    ".avi",
    ".mpg",
    ".mpeg",
    ".ts",
    ".mts",
    ".m2ts",
    ".wmv",
    ".flv",
    ".3gp",
    ".ogv",
    ".mxf",
)

#: Manifest CSV columns: ``path`` is required, the others are optional per-video
#: options (an empty cell keeps the command line's value).
MANIFEST_COLUMNS = {
    "path": "video file, image folder or image glob; relative to the manifest's folder",
    "fps": "frame rate of an image sequence, frames/s",
    "start": "first pair at or after this time, s",
    "end": "last pair before this time, s",
    "roi": "regions `[NAME=]x,y,w,h` (or a polygon), several separated by `|`",
    "expect": "expected direction `90±30` or `NAME:90±30`, several separated by `|`",
    "m_per_px": "metres per pixel (adds m/s and km/h)",
}

_SECTORS = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")

#: The per-video summary table (plus the partition column ``video``).
SUMMARY_COLUMNS = (
    "path",
    "status",
    "error",
    "pairs",
    "duration_s",
    "dominant_direction_deg",
    "compass",
    "coherence",
    "speed",
    "speed_p90",
    "speed_unit",
    "moving_share",
    "alerts",
    "reference",
    "method",
    "speed_m_s",
    "speed_km_h",
    "chunks",
    "seconds",
    "fingerprint",
    *(f"sector_{s}" for s in _SECTORS),
)

ROW_FILE_COLUMNS = ("path", *ROW_COLUMNS)
#: Dask event topic: chunk tasks log ``{"video", "chunk", "pairs"}`` as they go and
#: ``{"start": True, "pid"}`` when they begin computing (``client.get_events(TOPIC)``).
TOPIC = "flowdir-batch"
_PART = "part-0.parquet"


# --- inputs --------------------------------------------------------------------------------


def _hash(*parts: Any) -> str:
    return hashlib.sha1(repr(parts).encode()).hexdigest()


def _is_glob(text: str) -> bool:
    return any(ch in text for ch in "*?[")


def _images(pattern: str) -> list[str]:
    if os.path.isdir(pattern):
        names = [str(p) for p in Path(pattern).iterdir()]
    else:
        names = globlib.glob(pattern)
    return sorted(n for n in names if Path(n).suffix.lower() in IMAGE_EXTENSIONS)


def video_id(path: str | Path) -> str:
    """A stable, unique, path-safe id for a video file or an image sequence.

    ``<stem>-<12 hex digits>``: the name stem (for people) and a SHA-1 prefix of the
    resolved absolute path, the size in bytes and the modification time in ns (of
    each image, for an image folder or glob). The same unchanged file gets the same
    id in every run, which is what lets a run resume; a file that is replaced or
    edited gets a new id (and its old results are dropped by the next run).
    """
    text = str(path)
    p = Path(text) if _is_glob(text) else Path(text).resolve()
    if _is_glob(text) or p.is_dir():
        files = _images(str(p))
        stamp: Any = [(Path(f).name, *_stat(f)) for f in files]
        stem = p.name if p.is_dir() else p.parent.name
    else:
        stamp = _stat(p)
        stem = p.stem
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", stem).strip("._")[:40] or "video"
    return f"{stem}-{_hash(str(p), stamp)[:12]}"


def _stat(p: str | Path) -> tuple[int, int] | None:
    try:
        st = os.stat(p)
    except OSError:
        return None  # a missing file still gets an id: its summary row says what is wrong
    return st.st_size, st.st_mtime_ns


def find_inputs(
    inputs: Sequence[str | Path],
    *,
    fps: float | None = None,
    alert_after: float = 0.5,
    hysteresis: float = 5.0,
) -> list[tuple[str, dict[str, Any]]]:
    """Expand ``inputs`` into ``(path, per-video options)``, in order, each path once.

    * a ``.csv`` file is a manifest (see :data:`MANIFEST_COLUMNS`);
    * another file is a video;
    * a folder is searched recursively for files ending in :data:`VIDEO_EXTENSIONS`;
      with ``fps``, every folder holding images is also one image sequence;
    * a glob (``*``, ``?``, ``[``; ``**`` recurses) is expanded and each match
      taken as above.

    ``alert_after`` and ``hysteresis`` apply to the manifests' ``expect`` cells.
    Raises :class:`FlowdirError` for an input that names nothing usable.
    """
    out: dict[str, dict[str, Any]] = {}

    def add(path: str, opts: dict[str, Any], origin: str) -> None:
        key = str(Path(path).resolve()) if not _is_glob(path) else path
        if key in out and out[key] != opts:
            raise FlowdirError(f"{origin}: {path} is listed twice with different options")
        out.setdefault(key, opts)

    def walk(folder: Path, origin: str) -> int:
        n = 0
        for dirpath, dirnames, filenames in os.walk(folder):
            dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
            names = sorted(f for f in filenames if not f.startswith("."))
            for f in names:
                if Path(f).suffix.lower() in VIDEO_EXTENSIONS:
                    add(os.path.join(dirpath, f), {}, origin)
                    n += 1
            if fps is not None and any(Path(f).suffix.lower() in IMAGE_EXTENSIONS for f in names):
                add(dirpath, {"fps": fps}, origin)
                n += 1
        return n

    for item in inputs:
        text = str(item)
        if _is_glob(text) and not os.path.exists(text):
            matches = sorted(globlib.glob(text, recursive=True))
            n = 0
            for m in matches:
                if os.path.isdir(m):
                    n += walk(Path(m), text)
                elif Path(m).suffix.lower() in VIDEO_EXTENSIONS:
                    add(m, {}, text)
                    n += 1
            if not n:
                raise FlowdirError(f"{text}: matches no videos ({len(matches)} paths matched)")
        elif os.path.isdir(text):
            if not walk(Path(text), text):
                hint = "" if fps is not None else "; give --fps to read image folders"
                raise FlowdirError(f"{text}: no videos found in the folder{hint}")
        elif os.path.isfile(text):
            if text.lower().endswith(".csv"):
                for path, opts in read_manifest(
                    text, alert_after=alert_after, hysteresis=hysteresis
                ):
                    add(path, opts, text)
            elif Path(text).suffix.lower() in IMAGE_EXTENSIONS:
                raise FlowdirError(
                    f"{text}: an image; give its folder (with --fps) for an image sequence"
                )
            else:
                add(text, {}, text)
        else:
            raise FlowdirError(f"{text}: no such file or folder")
    return [(path, opts) for path, opts in out.items()]


def _number(cell: str, name: str, where: str) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise FlowdirError(f"{where}: column {name}: {cell!r} is not a number") from None
    if not math.isfinite(v):
        raise FlowdirError(f"{where}: column {name}: {cell!r} is not a finite number")
    return v


def read_manifest(
    path: str | Path, *, alert_after: float = 0.5, hysteresis: float = 5.0
) -> list[tuple[str, dict[str, Any]]]:
    """``(path, options)`` per row of a manifest CSV (columns: :data:`MANIFEST_COLUMNS`).

    Options use :func:`flowdir.video.analyze_video`'s names (``fps``, ``start``,
    ``end``, ``regions``, ``expect``, ``m_per_px``); ``expect`` cells get
    ``alert_after`` (s) and ``hysteresis`` (°).
    """
    base = Path(path).resolve().parent
    try:
        f = open(path, newline="", encoding="utf-8-sig")
    except OSError as exc:
        raise FlowdirError(f"{path}: cannot open the manifest ({exc.strerror})") from None
    rows = []
    with f:
        reader = csv.DictReader(f)
        names = [n.strip() for n in reader.fieldnames or []]
        if "path" not in names:
            raise FlowdirError(
                f"{path}: a manifest needs a 'path' column; header is {','.join(names) or 'empty'}"
            )
        unknown = [n for n in names if n not in MANIFEST_COLUMNS]
        if unknown:
            raise FlowdirError(
                f"{path}: unknown manifest column(s) {', '.join(unknown)}; "
                f"known: {', '.join(MANIFEST_COLUMNS)}"
            )
        reader.fieldnames = names
        for row in reader:
            where = f"{path}:{reader.line_num}"
            cells = {k: (v or "").strip() for k, v in row.items() if k is not None}
            if not cells.get("path"):
                raise FlowdirError(f"{where}: the path is empty")
            p = cells["path"]
            p = p if os.path.isabs(p) else str(base / p)
            opts: dict[str, Any] = {}
            for name in ("fps", "start", "end", "m_per_px"):
                if cells.get(name):
                    opts[name] = _number(cells[name], name, where)
            if cells.get("roi"):
                try:
                    opts["regions"] = _regions(cells["roi"].split("|"))
                except FlowdirError as exc:
                    raise FlowdirError(f"{where}: {exc}") from None
            if cells.get("expect"):
                try:
                    opts["expect"] = parse_expect(
                        [t.strip() for t in cells["expect"].split("|")],
                        min_duration=alert_after,
                        hysteresis=hysteresis,
                    )
                except FlowdirError as exc:
                    raise FlowdirError(f"{where}: {exc}") from None
            if (os.path.isdir(p) or _is_glob(p)) and "fps" not in opts:
                raise FlowdirError(f"{where}: {p} is an image sequence; give its fps")
            rows.append((p, opts))
    return rows


def _regions(texts: Sequence[str]) -> tuple[Region, ...]:
    out = []
    for i, text in enumerate(texts):
        reg = Region.parse(text)
        out.append(reg if reg.name else Region(f"roi{i + 1}", reg.rect, reg.polygon))
    return tuple(out)


# --- jobs and the chunk plan -------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    """One video to analyse: its id, path and :func:`analyze_video` options.

    ``fingerprint`` hashes the id and the options: results made with other
    options are redone, not reused.
    """

    video: str
    path: str
    options: dict[str, Any]
    fingerprint: str

    @classmethod
    def make(cls, path: str, options: dict[str, Any]) -> Job:
        vid = video_id(path)
        return cls(vid, path, dict(options), _hash(vid, sorted(options.items()))[:16])


def _plan(
    job: Job, probe: dict[str, Any], chunk_seconds: float | None
) -> list[tuple[float | None, float | None]]:
    """Time ranges ``[start, end)`` that tile the video's range, each ≥ ``chunk_seconds``.

    Boundaries fall half a frame before a kept frame (one every ``step`` frames,
    counted from the range's first frame), so every chunk starts on the frame one
    pass would have kept and the pair across a boundary belongs to the chunk
    before it. That assumes a constant frame rate; with a variable one, step 1
    still tiles exactly (boundaries between any two frames do).
    """
    start, end = job.options.get("start"), job.options.get("end")
    fps, duration = probe.get("fps"), probe.get("duration")
    stop = end if end is not None else duration
    if not chunk_seconds or not fps or stop is None:
        return [(start, end)]
    step = int(job.options.get("step", 1))
    first = max(0, math.ceil((start or 0.0) * fps - 1e-6))
    per_chunk = max(step, round(chunk_seconds * fps / step) * step)
    n = max(1, math.floor((stop * fps - first) / per_chunk))
    bounds = [(first + k * per_chunk - 0.5) / fps for k in range(1, n)]
    return list(zip([start, *bounds], [*bounds, end], strict=True))


# --- the dataset ---------------------------------------------------------------------------


def _part(out: Path, table: str, vid: str) -> Path:
    return out / table / f"video={vid}" / _PART


def _workdir(out: Path, job: Job, plan: list[tuple[float | None, float | None]]) -> Path:
    return out / "_work" / job.video / _hash(job.fingerprint, plan)[:12]


def _write(out: Path, table: str, vid: str, rows: list[dict[str, Any]], columns: Sequence[str]):
    part = _part(out, table, vid)
    part.parent.mkdir(parents=True, exist_ok=True)
    for stale in part.parent.glob(".*.tmp"):  # left by a writer that was killed
        stale.unlink(missing_ok=True)
    write_rows(part, rows, columns=columns, metadata={"flowdir.video": vid})


def _remove(out: Path, vid: str, tables: Sequence[str] = ("rows", "events", "summary")) -> None:
    for table in tables:  # the summary (the completion marker) last
        shutil.rmtree(out / table / f"video={vid}", ignore_errors=True)


def _summary_on_disk(out: Path, vid: str) -> dict[str, Any] | None:
    import pyarrow.parquet as pq

    part = _part(out, "summary", vid)
    try:
        rows = pq.read_table(part).to_pylist()
    except (OSError, ValueError):
        return None
    return {"video": vid, **rows[0]} if rows else None


def _done(out: Path, job: Job) -> dict[str, Any] | None:
    s = _summary_on_disk(out, job.video)
    if s and s.get("status") == "ok" and s.get("fingerprint") == job.fingerprint:
        return s
    return None


def read(out: str | Path, table: str = "rows") -> Any:
    """One table of a batch dataset as a ``pyarrow.Table``, with the ``video`` column.

    ``table`` is ``"rows"``, ``"events"`` or ``"summary"``. The same as
    ``pyarrow.dataset.dataset(OUT/table, partitioning=hive with video: string)``.
    """
    import pyarrow as pa
    import pyarrow.dataset as ds

    if table not in ("rows", "events", "summary"):
        raise FlowdirError(f"table must be rows, events or summary; got {table!r}")
    folder = Path(out) / table
    if not folder.is_dir():
        raise FlowdirError(f"{folder}: no such table (not a flowdir batch dataset?)")
    part = ds.partitioning(pa.schema([("video", pa.string())]), flavor="hive")
    return ds.dataset(folder, format="parquet", partitioning=part).to_table()


def _existing(out: Path) -> dict[str, dict[str, Any]]:
    """The summaries already in the dataset, by video id."""
    folder = out / "summary"
    if not folder.is_dir():
        return {}
    found = {}
    for d in folder.glob("video=*"):
        s = _summary_on_disk(out, d.name[len("video=") :])
        if s is not None:
            found[s["video"]] = s
    return found


# --- the tasks (run on workers) -----------------------------------------------------------


def _report(msg: dict[str, Any]) -> None:
    try:
        from distributed import get_worker

        get_worker().log_event(TOPIC, msg)
    except (ImportError, ValueError):
        pass  # not on a worker (called directly)


def _probe(job: Job) -> dict[str, Any]:
    """What the chunk plan needs: frame rate, duration and frame count; or the error."""
    from .video import open_source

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

    from .video import analyze_video, keep_freed_memory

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

    from . import video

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
    from . import video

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


# --- the run -----------------------------------------------------------------------------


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
    from . import estimators

    t0 = time.perf_counter()
    estimators.get_method(method)  # an unknown method is a command-line error, not 100 failures
    if chunk_seconds is not None and not (chunk_seconds > 0 and math.isfinite(chunk_seconds)):
        raise FlowdirError(f"chunk_seconds must be > 0; got {chunk_seconds!r}")
    if workers is not None and (scheduler is not None or workers < 1):
        raise FlowdirError(
            "--workers is for the local cluster (≥ 1); a --scheduler's cluster has its own"
        )
    if fps is not None:
        from . import motion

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
