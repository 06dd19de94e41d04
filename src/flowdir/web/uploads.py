"""The uploaded videos, for the jobs and uploads APIs alike: the built-in sample clip,
the upload store (``app.state.jobs.store``), saving a multipart file into it, and
reading a stored video (what it holds, its first frame).

:mod:`.api_uploads` and :mod:`.api_jobs` both import this module; neither imports
the other.
"""

from __future__ import annotations

import functools
import importlib.resources
import json
import re
import shutil
from pathlib import Path, PurePath
from typing import Any

from fastapi import Request
from fastapi.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from ..motion import FlowdirError
from ..viz import png_bytes
from .errors import ApiError
from .jobs import JobManager
from .store import Upload

__all__ = [
    "SAMPLE_ID",
    "SAMPLE_NAME",
    "first_frame_png",
    "gone",
    "manager",
    "probe",
    "sample_info",
    "sample_path",
    "sample_truth",
    "save_upload",
    "stored",
    "too_large",
]

SAMPLE_ID = "sample"
SAMPLE_NAME = "sample.mp4"

_SUFFIX = re.compile(r"^\.[a-z0-9]{1,8}$")


def sample_path() -> Path:
    """The sample clip shipped with flowdir (written by scripts/make_sample_clip.py)."""
    return Path(str(importlib.resources.files("flowdir") / "data" / SAMPLE_NAME))


@functools.cache
def sample_truth() -> dict[str, Any]:
    """How the sample clip's disc really moves (sample.json, written with the clip)."""
    return json.loads(sample_path().with_suffix(".json").read_text())


@functools.cache
def sample_info() -> dict[str, Any]:
    """What the sample clip holds (:func:`probe`'s answer), read once."""
    return probe(sample_path())


def probe(path: Path, filename: str = "") -> dict[str, Any]:
    """What a video holds (size, rate, length); FlowdirError naming ``filename`` if no video."""
    from .. import video

    name = filename or path.name
    if path.suffix.lower() in video.IMAGE_EXTENSIONS:
        raise FlowdirError(
            f"{name}: is an image; a job analyses a video (two images go to /api/v1/flow)"
        )
    try:
        src = video.open_source(path)
        first = next(iter(src), None)
    except FlowdirError as exc:
        raise FlowdirError(str(exc).replace(str(path), name)) from None
    if first is None:
        raise FlowdirError(f"{name}: has no frames")
    i = src.info
    return {
        "media": "video",
        "width": i.width,
        "height": i.height,
        "fps": i.fps,
        "duration_s": i.duration,
        "frames": i.frames,
    }


def first_frame_png(path: Path) -> bytes:
    from .. import video

    src = video.open_source(path, color=True)
    frames = iter(src)
    try:
        frame = next(frames)
    finally:
        frames.close()  # type: ignore[attr-defined]
    return png_bytes(frame.color)


def manager(request: Request) -> JobManager:
    return request.app.state.jobs


def gone(upload_id: str | None) -> str:
    return f"no upload with id {upload_id!r} (uploads are kept for a day after their last use)"


def stored(request: Request, upload_id: str) -> Upload:
    up = manager(request).store.get_upload(upload_id)
    if up is None:
        raise ApiError(404, gone(upload_id), "upload")
    return up


def _clean_name(name: str | None) -> str:
    """A client's file name for display only: the last path part, printable, ≤ 200 chars."""
    base = PurePath((name or "").replace("\\", "/")).name
    return "".join(c for c in base if c.isprintable())[:200]


async def save_upload(request: Request, upload: Any, field: str) -> tuple[Any, str]:
    """Check a multipart file and store it in ``uploads/`` under a generated name."""
    limit = int(request.app.state.max_upload_mb * 2**20)
    if not isinstance(upload, UploadFile):
        raise ApiError(
            422, f"{field} is required (a multipart upload field named {field!r})", field
        )
    if upload.size is not None and upload.size > limit:
        raise ApiError(413, too_large(request.app.state.max_upload_mb), field)
    if not upload.size:
        raise ApiError(422, f"{field} is empty", field)
    filename = _clean_name(upload.filename)
    suffix = PurePath(filename).suffix.lower()
    dest = manager(request).store.new_upload_path(suffix if _SUFFIX.match(suffix) else "")
    await run_in_threadpool(_save, upload, dest)
    return dest, filename


def too_large(mb: float) -> str:
    return f"the upload is larger than this server's limit of {mb:g} MiB"


def _save(upload: UploadFile, dest: Any) -> None:
    upload.file.seek(0)
    part = dest.with_name(dest.name + ".part")
    with open(part, "wb") as out:
        shutil.copyfileobj(upload.file, out, 1 << 20)
    part.rename(dest)
