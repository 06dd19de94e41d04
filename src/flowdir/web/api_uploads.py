"""``/api/v1/uploads``: store a video once, see its first frame, then run jobs on it.

A page uploads the video here, shows the first frame so that people can draw a
region on it, and starts jobs with ``upload=<id>`` (``POST /api/v1/jobs``) without
sending the file again. The id ``sample`` is the built-in sample clip.
"""

from __future__ import annotations

import functools
from typing import Any

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response

from ..motion import FlowdirError
from .errors import ApiError
from .uploads import (
    SAMPLE_ID,
    SAMPLE_NAME,
    first_frame_png,
    probe,
    sample_path,
    sample_truth,
    save_upload,
    stored,
)
from .uploads import manager as _manager

__all__ = ["SAMPLE_ID", "SAMPLE_NAME", "probe", "router", "sample_path", "sample_truth"]

router = APIRouter(prefix="/api/v1/uploads", tags=["uploads"])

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
