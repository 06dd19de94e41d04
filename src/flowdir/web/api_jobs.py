"""``/api/v1/jobs``: upload a file, follow the job, fetch or cancel it.

The app keeps its :class:`~flowdir.web.jobs.JobManager` in ``app.state.jobs``
and the upload limit (MiB) in ``app.state.max_upload_mb``.
"""

from __future__ import annotations

import asyncio
import csv
import io
import json
import re
import shutil
from collections.abc import AsyncIterator, Iterator
from pathlib import PurePath
from typing import Any, Literal

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, StreamingResponse
from starlette.datastructures import UploadFile

from .errors import ApiError
from .jobs import Job, JobManager, QueueFull, runner_unavailable

__all__ = ["router"]

router = APIRouter(prefix="/api/v1/jobs", tags=["jobs"])

_SUFFIX = re.compile(r"^\.[a-z0-9]{1,8}$")
_RESERVED_OPTIONS = {"path", "progress", "cancel"}
_SSE_POLL_S = 0.25
_SSE_KEEPALIVE_S = 15.0

_UPLOAD_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["file"],
                    "properties": {
                        "file": {"type": "string", "format": "binary"},
                        "options": {
                            "type": "string",
                            "description": "JSON object of keyword options for the analysis",
                        },
                    },
                }
            }
        },
    }
}


def _manager(request: Request) -> JobManager:
    return request.app.state.jobs


def _job(request: Request, job_id: str) -> Job:
    job = _manager(request).get(job_id)
    if job is None:
        raise ApiError(404, f"no job with id {job_id!r} (it may have been cleaned up)", "job_id")
    return job


def _clean_name(name: str | None) -> str:
    """A client's file name for display only: the last path part, printable, ≤ 200 chars."""
    base = PurePath((name or "").replace("\\", "/")).name
    return "".join(c for c in base if c.isprintable())[:200]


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


@router.post(
    "",
    status_code=202,
    summary="Upload a file and queue a job on it",
    openapi_extra=_UPLOAD_BODY,
    responses={
        202: {"description": "The job, queued."},
        413: {"description": "The upload is larger than the server's limit."},
        429: {"description": "Too many jobs are waiting."},
        503: {"description": "This build cannot run such jobs."},
    },
)
async def create_job(request: Request) -> JSONResponse:
    manager = _manager(request)
    reason = runner_unavailable(manager.runner)
    if reason:
        raise ApiError(503, reason)
    try:  # before reading the body: refuse early rather than after a long upload
        manager.check_capacity()
    except QueueFull as exc:
        raise ApiError(429, str(exc)) from None
    limit = int(request.app.state.max_upload_mb * 2**20)
    async with request.form(max_files=1, max_fields=8) as form:
        upload = form.get("file")
        if not isinstance(upload, UploadFile):
            raise ApiError(422, "file is required (a multipart upload field named 'file')", "file")
        if upload.size is not None and upload.size > limit:
            raise ApiError(413, too_large(request.app.state.max_upload_mb), "file")
        if not upload.size:
            raise ApiError(422, "file is empty", "file")
        options = _options(form.get("options"))
        filename = _clean_name(upload.filename)
        suffix = PurePath(filename).suffix.lower()
        dest = manager.store.new_upload_path(suffix if _SUFFIX.match(suffix) else "")
        await run_in_threadpool(_save, upload, dest)
    try:
        job = manager.submit(dest, filename=filename, options=options)
    except QueueFull as exc:
        dest.unlink(missing_ok=True)
        raise ApiError(429, str(exc)) from None
    return JSONResponse(
        job.to_dict(), status_code=202, headers={"Location": f"/api/v1/jobs/{job.id}"}
    )


def too_large(mb: float) -> str:
    return f"the upload is larger than this server's limit of {mb:g} MiB"


def _save(upload: UploadFile, dest: Any) -> None:
    upload.file.seek(0)
    part = dest.with_name(dest.name + ".part")
    with open(part, "wb") as out:
        shutil.copyfileobj(upload.file, out, 1 << 20)
    part.rename(dest)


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
    result = await run_in_threadpool(_manager(request).store.result, job_id)
    if result is None:
        raise ApiError(404, f"job {job_id} has no stored results", "job_id")
    if format == "csv":
        return StreamingResponse(
            _csv(result.rows),
            media_type="text/csv; charset=utf-8",
            headers={"Content-Disposition": f'attachment; filename="flowdir-{job_id}.csv"'},
        )
    return JSONResponse(
        {
            "job": job.to_dict(),
            "summary": result.summary,
            "rows": result.rows,
            "events": result.events,
        }
    )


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
