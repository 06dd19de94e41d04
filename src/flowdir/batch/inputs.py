"""The inputs of a batch: files, folders, globs and manifest CSVs, and each video's id."""

from __future__ import annotations

import csv
import glob as globlib
import hashlib
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..motion import FlowdirError
from ..video import IMAGE_EXTENSIONS, AnalysisOptions, OptionError, parse_expect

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
    "line": "counting lines `NAME=x1,y1,x2,y2` (source pixels, y down), several separated by `|`",
    "min_area": "least moving area, px² of the source (for a pair to move, and an object)",
    "min_speed": "objects slower than this are dropped, px/s of the source",
    "noise_floor": "still below this displacement, px per pair (source pixels)",
}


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


def read_manifest(
    path: str | Path, *, alert_after: float = 0.5, hysteresis: float = 5.0
) -> list[tuple[str, dict[str, Any]]]:
    """``(path, options)`` per row of a manifest CSV (columns: :data:`MANIFEST_COLUMNS`).

    Each row's cells are read by :meth:`AnalysisOptions.parse` (a bad cell is an
    error naming the file, line and column); ``options`` are the given cells as
    :func:`flowdir.video.analyze_video`'s names (``fps``, ``start``, ``end``,
    ``regions``, ``expect``, ``m_per_px``, ``lines``, ``min_area``, ``min_speed``,
    ``noise_floor``); ``expect`` cells get ``alert_after`` (s)
    and ``hysteresis`` (°).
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
            p = cells.pop("path", "")
            if not p:
                raise FlowdirError(f"{where}: the path is empty")
            p = p if os.path.isabs(p) else str(base / p)
            cells = {k: v for k, v in cells.items() if v}
            for name in ("roi", "expect", "line"):
                if name in cells:
                    cells[name] = [t.strip() for t in cells[name].split("|")]
            opts = _row_options(where, cells, alert_after, hysteresis)
            if (os.path.isdir(p) or _is_glob(p)) and "fps" not in opts:
                raise FlowdirError(f"{where}: {p} is an image sequence; give its fps")
            rows.append((p, opts))
    return rows


def _row_options(
    where: str, cells: dict[str, Any], alert_after: float, hysteresis: float
) -> dict[str, Any]:
    """A row's cells read by :meth:`AnalysisOptions.parse`, as analyze_video's names.

    ``expect`` may name the command line's regions: without a ``roi`` cell, its
    scopes are checked with the command line's options (by :meth:`Job.make`).
    """
    timing = {"alert_after": alert_after, "hysteresis": hysteresis}
    row = dict(cells)
    scoped = "roi" not in row and any(":" in t for t in row.get("expect", ()))
    texts = row.pop("expect") if scoped else None
    try:
        o = AnalysisOptions.parse({**row, **timing})
        opts = {k: getattr(o, k) for k in row if k not in ("roi", "line")}
        if "roi" in row:
            opts["regions"] = o.regions
        if "line" in row:
            opts["lines"] = o.lines
        if scoped:
            opts["expect"] = parse_expect(texts, min_duration=alert_after, hysteresis=hysteresis)
    except OptionError as exc:
        raise FlowdirError(_cell_error(where, exc, cells)) from None
    except FlowdirError as exc:  # parse_expect's
        raise FlowdirError(_cell_error(where, OptionError("expect", str(exc)), cells)) from None
    return opts


def _cell_error(where: str, exc: OptionError, cells: dict[str, Any]) -> str:
    """``exc`` at ``where`` (file:line), naming the column when a cell is at fault."""
    msg, name = str(exc), exc.field.split(".")[0]
    if name not in cells:
        return f"{where}: {msg}"
    if msg.startswith(name):
        return f"{where}: column {name}{msg[len(name) :]}"
    return f"{where}: {msg} (column {name})"
