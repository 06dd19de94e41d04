"""The Parquet dataset on disk: its tables' parts, the work folders of chunks in
progress, the summaries (each video's completion marker) and :func:`read`."""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .._results import write_rows
from ..motion import FlowdirError
from ..video import ROW_COLUMNS
from ..video.pipeline import COUNT_COLUMNS, OBJECT_COLUMNS
from .inputs import _hash
from .plan import Job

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
    "still_s",
    "alerts",
    "tracks",
    "crossings",
    "lines",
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
#: The objects table: one row per confirmed track's detection per pair.
OBJECT_FILE_COLUMNS = ("path", *OBJECT_COLUMNS)
#: The counts table: per line, heading and time bin.
COUNT_FILE_COLUMNS = tuple(COUNT_COLUMNS)
#: Every per-video table, the summary (the completion marker) last.
TABLES = ("rows", "events", "objects", "counts", "summary")
_PART = "part-0.parquet"


def _part(out: Path, table: str, vid: str) -> Path:
    return out / table / f"video={vid}" / _PART


def _workdir(out: Path, job: Job, plan: list[tuple[float | None, float | None]]) -> Path:
    return out / "_work" / job.video / _hash(job.fingerprint, plan)[:12]


#: A temporary file older than this is left over from a writer that was killed (a live
#: writer renames its file within seconds); younger ones may belong to another process.
_STALE_TMP_S = 3600.0


def _write(
    out: Path,
    table: str,
    vid: str,
    rows: list[dict[str, Any]],
    columns: Sequence[str],
    metadata: dict[str, str] | None = None,
):
    """Write one table's part for ``vid`` atomically (temporary name, then rename)."""
    part = _part(out, table, vid)
    part.parent.mkdir(parents=True, exist_ok=True)
    now = time.time()
    for stale in part.parent.glob(".*.tmp"):  # left by a writer that was killed
        try:  # never another live writer's file: only ours or old ones
            mine = stale.name.endswith(f".{os.getpid()}.tmp")
            if mine or now - stale.stat().st_mtime > _STALE_TMP_S:
                stale.unlink(missing_ok=True)
        except OSError:
            pass
    write_rows(part, rows, columns=columns, metadata={**(metadata or {}), "flowdir.video": vid})


def _metadata(job: Job, speed_unit: str = "px/s") -> dict[str, str]:
    """The Parquet metadata of ``flowdir video`` (reference, source, method) and the units."""
    o = job.options
    meta = {
        "flowdir.reference": str(o.get("reference", "right-ccw")),
        "flowdir.source": job.path,
        "flowdir.method": str(o.get("method", "fast")),
        "flowdir.speed_unit": speed_unit,
    }
    if o.get("m_per_px") is not None:
        meta["flowdir.m_per_px"] = repr(float(o["m_per_px"]))
    return meta


def _remove(out: Path, vid: str, tables: Sequence[str] = TABLES) -> None:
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

    ``table`` is ``"rows"``, ``"events"``, ``"objects"``, ``"counts"`` or
    ``"summary"``. The same as ``pyarrow.dataset.dataset(OUT/table, partitioning=hive
    with video: string)``. ``objects`` and ``counts`` exist once a video was analysed
    with objects on (the default) / with counting lines.
    """
    import pyarrow as pa
    import pyarrow.dataset as ds

    if table not in TABLES:
        raise FlowdirError(f"table must be one of {', '.join(TABLES)}; got {table!r}")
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
