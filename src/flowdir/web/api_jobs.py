"""``/api/v1/jobs``: upload a file (or name a stored upload), follow the job, fetch or cancel it.

The app keeps its :class:`~flowdir.web.jobs.JobManager` in ``app.state.jobs``
and the upload limit (MiB) in ``app.state.max_upload_mb``.
"""

from __future__ import annotations

import asyncio
import csv
import functools
import io
import json
import re
import shutil
from collections.abc import AsyncIterator, Iterator
from pathlib import PurePath
from typing import Any, Literal

import anyio
from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse
from starlette.datastructures import UploadFile

from ..motion import FlowdirError
from . import uploads
from .errors import ApiError
from .jobs import Job, JobManager, QueueFull
from .options import OptionError
from .uploads import manager as _manager
from .uploads import save_upload
from .uploads import too_large as too_large  # app.py: api_jobs.too_large

__all__ = ["router"]

router = APIRouter(prefix="/api/v1/jobs", tags=["jobs"])

_FILE = re.compile(r"^[a-z0-9_-]{1,40}\.[a-z0-9]{1,5}$")
_RESERVED_OPTIONS = {"path", "progress", "cancel", "outdir", "filename"}
_SSE_POLL_S = 0.25
_SSE_KEEPALIVE_S = 15.0

_UPLOAD_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {
                        "file": {
                            "type": "string",
                            "format": "binary",
                            "description": "The video (or give `upload`)",
                        },
                        "upload": {
                            "type": "string",
                            "description": "Instead of `file`: the id of a stored upload "
                            "(POST /api/v1/uploads), or `sample` for the built-in clip",
                        },
                        "options": {
                            "type": "string",
                            "description": "JSON object of options for the analysis "
                            '(docs/web.md), e.g. {"method": "fast", "expect": "90±30"}',
                        },
                    },
                }
            }
        },
    }
}


def _job(request: Request, job_id: str) -> Job:
    job = _manager(request).get(job_id)
    if job is None:
        raise ApiError(404, f"no job with id {job_id!r} (it may have been cleaned up)", "job_id")
    return job


def _options(text: Any) -> dict[str, Any]:
    if text is None or text == "":
        return {}
    if not isinstance(text, str):
        raise ApiError(422, "options must be a JSON object (text), not a file", "options")
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ApiError(422, f"options is not valid JSON ({exc.msg})", "options") from None
    if not isinstance(value, dict):
        raise ApiError(422, "options must be a JSON object of keyword options", "options")
    bad = _RESERVED_OPTIONS & set(value)
    if bad:
        raise ApiError(422, f"options may not set {', '.join(sorted(bad))}", "options")
    return value


def _checked(manager: JobManager, options: dict[str, Any]) -> dict[str, Any]:
    """The runner's verdict on the options (runners without ``check_options`` take any)."""
    check = getattr(manager.runner, "check_options", None)
    if check is None:
        return options
    try:
        return check(options)
    except OptionError as exc:
        raise ApiError(422, str(exc), exc.field) from None
    except FlowdirError as exc:
        raise ApiError(422, str(exc), "options") from None


@router.post(
    "",
    status_code=202,
    summary="Queue a video analysis on an upload (or a stored upload, or the sample clip)",
    openapi_extra=_UPLOAD_BODY,
    responses={
        202: {"description": "The job, queued."},
        404: {"description": "No stored upload with that id."},
        413: {"description": "The upload is larger than the server's limit."},
        422: {"description": "No file, or a bad option; `field` names it (options.NAME)."},
        429: {"description": "Too many jobs are waiting."},
    },
)
async def create_job(request: Request) -> JSONResponse:
    manager = _manager(request)
    try:  # before reading the body: refuse early rather than after a long upload
        manager.check_capacity()
    except QueueFull as exc:
        raise ApiError(429, str(exc)) from None
    stored = None
    async with request.form(max_files=1, max_fields=8) as form:
        upload, ref = form.get("file"), form.get("upload")
        options = _checked(manager, _options(form.get("options")))
        if isinstance(upload, UploadFile) and ref:
            raise ApiError(422, "give file or upload, not both", "upload")
        if ref:
            if not isinstance(ref, str):
                raise ApiError(422, "upload is the id of a stored upload, not a file", "upload")
            if ref == uploads.SAMPLE_ID:
                filename = uploads.SAMPLE_NAME
                dest = manager.store.new_upload_path(".mp4")
                await run_in_threadpool(shutil.copyfile, uploads.sample_path(), dest)
            else:
                stored = uploads.stored(request, ref)
                dest, filename = manager.store.upload_path(stored), stored.filename
        else:
            dest, filename = await save_upload(request, upload, "file")
    try:
        job = manager.submit(
            dest, filename=filename, options=options, from_upload=stored and stored.id
        )
    except QueueFull as exc:
        if stored is None:
            dest.unlink(missing_ok=True)
        raise ApiError(429, str(exc)) from None
    except KeyError:
        raise ApiError(404, uploads.gone(ref), "upload") from None
    return JSONResponse(
        job.to_dict(), status_code=202, headers={"Location": f"/api/v1/jobs/{job.id}"}
    )


@router.get("", summary="All jobs, oldest first")
async def list_jobs(request: Request) -> JSONResponse:
    return JSONResponse({"jobs": [j.to_dict() for j in _manager(request).store.jobs()]})


@router.get("/{job_id}", summary="A job's state and progress")
async def get_job(request: Request, job_id: str) -> JSONResponse:
    return JSONResponse(_job(request, job_id).to_dict())


@router.get(
    "/{job_id}/events",
    summary="A job's state and progress as server-sent events",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}}},
)
async def job_events(request: Request, job_id: str) -> StreamingResponse:
    """``event: progress`` with the job as JSON whenever it changes; ``event: end`` last."""
    first = _job(request, job_id)

    async def stream() -> AsyncIterator[str]:
        last, quiet, job = None, 0.0, first
        while True:
            data = json.dumps(job.to_dict())
            if data != last:
                last, quiet = data, 0.0
                yield f"event: progress\ndata: {data}\n\n"
            elif quiet >= _SSE_KEEPALIVE_S:
                quiet = 0.0
                yield ": keep-alive\n\n"
            if job.done:
                yield f"event: end\ndata: {data}\n\n"
                return
            await asyncio.sleep(_SSE_POLL_S)
            quiet += _SSE_POLL_S
            if await request.is_disconnected():
                return
            job = _manager(request).get(job_id)
            if job is None:  # deleted meanwhile
                yield f"event: end\ndata: {json.dumps({'id': job_id, 'state': 'deleted'})}\n\n"
                return

    return StreamingResponse(
        stream(), media_type="text/event-stream", headers={"Cache-Control": "no-store"}
    )


@router.get("/{job_id}/results", summary="A finished job's results (JSON or CSV rows)")
async def job_results(
    request: Request,
    job_id: str,
    format: Literal["json", "csv"] = Query("json", description="json: everything; csv: rows"),
) -> Any:
    job = _job(request, job_id)
    if job.state != "succeeded":
        if job.state == "failed":
            why = f"job {job_id} failed: {job.error}"
        elif job.state == "cancelled":
            why = f"job {job_id} was cancelled"
        else:
            why = f"job {job_id} is {job.state} ({job.progress:.0%}); results come when it is done"
        raise ApiError(409, why, "job_id")
    store = _manager(request).store
    result = await run_in_threadpool(store.result, job_id)
    if result is None:
        raise ApiError(404, f"job {job_id} has no stored results", "job_id")
    if format == "csv":
        stem = re.sub(r"[^A-Za-z0-9._-]+", "_", PurePath(job.filename).stem)[:80] or job_id
        return StreamingResponse(
            _csv(result.rows),
            media_type="text/csv; charset=utf-8",
            headers={"Content-Disposition": f'attachment; filename="{stem}-flowdir.csv"'},
        )
    folder = store.files_dir(job_id)
    files = {p.name for p in folder.iterdir() if _FILE.match(p.name)} if folder.is_dir() else set()
    files = sorted(files | set(_deferred(request, result)))
    return JSONResponse(
        {
            "job": job.to_dict(),
            "summary": result.summary,
            "rows": result.rows,
            "events": result.events,
            "files": {name: f"/api/v1/jobs/{job_id}/files/{name}" for name in files},
        }
    )


@router.get(
    "/{job_id}/files/{name}",
    summary="A file a finished job wrote (timeline.png, annotated.mp4, color.png, …)",
    response_class=FileResponse,
    responses={200: {"content": {"image/png": {}, "video/mp4": {}}}},
)
async def job_file(request: Request, job_id: str, name: str) -> FileResponse:
    """Files the runner wrote, or draws when first asked (see ``Runner.render_file``)."""
    job = _job(request, job_id)
    store = _manager(request).store
    path = store.files_dir(job_id) / name
    if not job.done:
        why = f"job {job_id} is {job.state}; its files come when it is done"
        raise ApiError(409, why, "job_id")
    if _FILE.match(name) and not path.is_file() and job.state == "succeeded":
        result = await run_in_threadpool(store.result, job_id)
        if result is not None and name in _deferred(request, result):
            draw = functools.partial(
                _manager(request).runner.render_file,
                name,
                job=job,
                result=result,
                upload=store.upload_path(job),
                outdir=store.files_dir(job_id),
            )
            try:
                await anyio.to_thread.run_sync(draw, limiter=request.app.state.flow_limiter)
            except (FlowdirError, OSError) as exc:
                why = f"job {job_id} cannot draw {name} any more: {exc}"
                raise ApiError(410, why, "name") from None
    if not _FILE.match(name) or not path.is_file():
        raise ApiError(404, f"job {job_id} has no file {name!r}", "name")
    return FileResponse(path, headers={"Cache-Control": "private, max-age=3600"})


def _deferred(request: Request, result: Any) -> tuple[str, ...]:
    names = getattr(_manager(request).runner, "deferred_files", None)
    return () if names is None else tuple(names(result))


def _csv(rows: list[dict[str, Any]]) -> Iterator[str]:
    """Rows as CSV: columns in order of first appearance; missing values empty."""
    columns = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, columns, restval="", lineterminator="\n")
    writer.writeheader()
    for i, row in enumerate(rows):
        writer.writerow({k: _cell(v) for k, v in row.items()})
        if i % 1000 == 999:
            yield buf.getvalue()
            buf.seek(0)
            buf.truncate()
    yield buf.getvalue()


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, dict | list):
        return json.dumps(v)
    return v


@router.delete("/{job_id}", summary="Cancel a job, or delete a finished one")
async def delete_job(request: Request, job_id: str) -> JSONResponse:
    """A queued or running job is cancelled (202); a finished one is deleted with its files."""
    job = _job(request, job_id)
    manager = _manager(request)
    if job.done:
        await run_in_threadpool(manager.store.delete, job_id)
        return JSONResponse({**job.to_dict(), "deleted": True})
    job = manager.cancel(job_id) or job
    return JSONResponse({**job.to_dict(), "deleted": False}, status_code=202)
