"""Results export: rows of per-pair statistics to CSV, JSON Lines or Parquet.

Files are written under a temporary name and renamed when closed, so a file
with the final name is always complete; a run that is interrupted (Ctrl-C, a
broken stream) still closes and renames what it wrote.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from .motion import FlowdirError

__all__ = ["ROW_TYPES", "RowWriter", "write_rows"]

FORMATS = {".csv": "csv", ".jsonl": "jsonl", ".ndjson": "jsonl", ".parquet": "parquet"}

#: Arrow types of the per-pair columns (see docs/video.md); unknown columns are strings.
ROW_TYPES = {
    "video": "string",
    "path": "string",
    "pair": "int64",
    "t": "float64",
    "dt": "float64",
    "frame": "int64",
    "scope": "string",
    "reference": "string",
    "speed_unit": "string",
    "alert": "bool",
    "status": "string",
    "error": "string",
    "start": "float64",
    "end": "float64",
    "duration": "float64",
    "pairs": "int64",
    # issue 12: still pairs, the camera's kind, per-object alerts
    "still": "bool",
    "camera_kind": "string",
    "camera_ambiguous": "bool",
    "track_id": "int64",
    # issue 12: object rows (OBJECT_COLUMNS) and line counts (COUNT_COLUMNS)
    "id": "int64",
    "crossed": "string",
    "line": "string",
    "count": "int64",
    # the batch summary table (docs/batch.md)
    "compass": "string",
    "method": "string",
    "fingerprint": "string",
    "alerts": "int64",
    "chunks": "int64",
    "tracks": "int64",
    "crossings": "int64",
    "lines": "string",
}


def _type(col: str) -> str:
    return ROW_TYPES.get(col, "float64")


class RowWriter:
    """Streams dict rows with fixed ``columns`` to ``path`` (format from the extension).

    Use as a context manager; rows are written as they come (Parquet in row groups).
    """

    def __init__(
        self,
        path: str | Path,
        columns: Sequence[str],
        *,
        metadata: dict[str, str] | None = None,
        group_rows: int = 4096,
    ) -> None:
        self.path = Path(path)
        fmt = FORMATS.get(self.path.suffix.lower())
        if fmt is None:
            raise FlowdirError(
                f"{self.path}: unknown results format; use one of {', '.join(FORMATS)}"
            )
        if not self.path.parent.exists():
            raise FlowdirError(f"{self.path}: the folder {self.path.parent} does not exist")
        self.fmt = fmt
        self.columns = list(columns)
        self.metadata = metadata or {}
        self.tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self._buf: list[dict[str, Any]] = []
        self._group = group_rows
        self.rows = 0
        try:
            if fmt == "parquet":
                import pyarrow as pa
                import pyarrow.parquet as pq

                self._schema = pa.schema(
                    [pa.field(c, _type(c)) for c in self.columns],
                    metadata={k.encode(): v.encode() for k, v in self.metadata.items()},
                )
                self._pq = pq.ParquetWriter(self.tmp, self._schema)
            else:
                self._f = open(self.tmp, "w", newline="", encoding="utf-8")
                if fmt == "csv":
                    self._csv = csv.DictWriter(
                        self._f, self.columns, extrasaction="ignore", lineterminator="\n"
                    )
                    self._csv.writeheader()
        except OSError as exc:
            raise FlowdirError(f"{self.path}: cannot write ({exc.strerror})") from None

    def write(self, rows: Iterable[dict[str, Any]]) -> None:
        if self.fmt == "parquet":
            self._buf.extend(rows)
            if len(self._buf) >= self._group:
                self._flush()
            return
        for row in rows:
            self.rows += 1
            if self.fmt == "csv":
                self._csv.writerow({k: _csv_value(row.get(k)) for k in self.columns})
            else:
                self._f.write(json.dumps({k: _json_value(row.get(k)) for k in self.columns}))
                self._f.write("\n")

    def _flush(self) -> None:
        import pyarrow as pa

        if not self._buf:
            return
        cols = {c: [_json_value(r.get(c)) for r in self._buf] for c in self.columns}
        self._pq.write_table(pa.table(cols, schema=self._schema))
        self.rows += len(self._buf)
        self._buf.clear()

    def close(self) -> Path:
        """Finish the file and give it its final name."""
        if self.fmt == "parquet":
            self._flush()
            self._pq.close()
        else:
            self._f.close()
        os.replace(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the file (nothing is renamed)."""
        try:
            if self.fmt == "parquet":
                self._pq.close()
            else:
                self._f.close()
        finally:
            self.tmp.unlink(missing_ok=True)

    def __enter__(self) -> RowWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _csv_value(v: Any) -> Any:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(round(v, 9))
    return v


def _json_value(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if hasattr(v, "item"):  # numpy scalars
        return _json_value(v.item())
    return v


def write_rows(
    path: str | Path,
    rows: Sequence[dict[str, Any]],
    columns: Sequence[str] | None = None,
    **kwargs: Any,
) -> Path:
    """Write all ``rows`` at once (columns default to the first row's keys)."""
    cols = list(columns or (rows[0].keys() if rows else []))
    w = RowWriter(path, cols, **kwargs)
    try:
        w.write(rows)
    except BaseException:
        w.abort()
        raise
    return w.close()
