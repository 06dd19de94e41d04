"""``/api/v1/uploads``: store a video once, see its first frame, then run jobs on it.

A page uploads the video here, shows the first frame so that people can draw a
region on it, and starts jobs with ``upload=<id>`` (``POST /api/v1/jobs``) without
sending the file again. The id ``sample`` is the built-in sample clip.
"""

from __future__ import annotations

import functools
import importlib.resources
import json
from pathlib import Path
from typing import Any

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response

from ..motion import FlowdirError
from ..viz import png_bytes
from .errors import ApiError
from .jobs import JobManager, Upload

__all__ = ["SAMPLE_ID", "SAMPLE_NAME", "probe", "router", "sample_path", "sample_truth"]

router = APIRouter(prefix="/api/v1/uploads", tags=["uploads"])

SAMPLE_ID = "sample"
SAMPLE_NAME = "sample.mp4"

_UPLOAD_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["file"],
                    "properties": {"file": {"type": "string", "format": "binary"}},
                }
            }
        },
    }
}


def sample_path() -> Path:
    """The sample clip shipped with flowdir (written by scripts/make_sample_clip.py)."""
    return Path(str(importlib.resources.files("flowdir") / "data" / SAMPLE_NAME))


@functools.cache
def sample_truth() -> dict[str, Any]:
    """How the sample clip's disc really moves (sample.json, written with the clip)."""
    return json.loads(sample_path().with_suffix(".json").read_text())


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


def _manager(request: Request) -> JobManager:
    return request.app.state.jobs


def gone(upload_id: str | None) -> str:
    return f"no upload with id {upload_id!r} (uploads are kept for a day after their last use)"


def stored(request: Request, upload_id: str) -> Upload:
    up = _manager(request).store.get_upload(upload_id)
    if up is None:
        raise ApiError(404, gone(upload_id), "upload")
    return up


def _answer(upload_id: str, filename: str, size: int, info: dict[str, Any]) -> dict[str, Any]:
    return {
        "id": upload_id,
        "filename": filename,
        "size": size,
        **info,
        "preview": f"/api/v1/uploads/{upload_id}/preview.png",
    }


@functools.cache
def _sample_answer() -> dict[str, Any]:
    path = sample_path()
    out = _answer(SAMPLE_ID, SAMPLE_NAME, path.stat().st_size, probe(path))
    out["truth"] = sample_truth()
    return out


@router.post(
    "",
    status_code=201,
    summary="Store a video and say what it holds",
    openapi_extra=_UPLOAD_BODY,
    responses={
        201: {"description": "The stored upload, with a link to its first frame."},
        413: {"description": "The upload is larger than the server's limit."},
        422: {"description": "No file, an empty one, or not a video."},
    },
)
async def create_upload(request: Request) -> JSONResponse:
    from .api_jobs import save_upload

    async with request.form(max_files=1, max_fields=2) as form:
        dest, filename = await save_upload(request, form.get("file"), "file")
    try:
        info = await run_in_threadpool(probe, dest, filename)
    except FlowdirError as exc:
        dest.unlink(missing_ok=True)
        raise ApiError(422, str(exc), "file") from None
    up = _manager(request).store.add_upload(dest, filename=filename, info=info)
    body = _answer(up.id, filename, dest.stat().st_size, info)
    return JSONResponse(body, status_code=201, headers={"Location": f"/api/v1/uploads/{up.id}"})


@router.get("/{upload_id}", summary="A stored upload (or `sample`, the built-in clip)")
async def get_upload(request: Request, upload_id: str) -> JSONResponse:
    if upload_id == SAMPLE_ID:
        return JSONResponse(await run_in_threadpool(_sample_answer))
    up = stored(request, upload_id)
    path = _manager(request).store.upload_path(up)
    return JSONResponse(_answer(up.id, up.filename, path.stat().st_size, up.info))


@router.get(
    "/{upload_id}/preview.png",
    summary="The first frame of a stored upload, as PNG",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}},
)
async def preview(request: Request, upload_id: str) -> Response:
    if upload_id == SAMPLE_ID:
        path = sample_path()
    else:
        path = _manager(request).store.upload_path(stored(request, upload_id))
    try:
        data = await run_in_threadpool(first_frame_png, path)
    except FlowdirError as exc:  # it was a video when stored; the file went bad since
        raise ApiError(422, str(exc).replace(str(path), "the upload"), "upload") from None
    return Response(
        data, media_type="image/png", headers={"Cache-Control": "private, max-age=3600"}
    )


@router.delete("/{upload_id}", summary="Forget a stored upload (jobs on it keep their copy)")
async def delete_upload(request: Request, upload_id: str) -> JSONResponse:
    if upload_id == SAMPLE_ID:
        raise ApiError(409, "the sample clip is part of flowdir and cannot be deleted", "upload")
    up = stored(request, upload_id)
    await run_in_threadpool(_manager(request).store.delete_upload, up.id)
    return JSONResponse({"id": up.id, "deleted": True})
