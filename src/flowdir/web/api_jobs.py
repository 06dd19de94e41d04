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
import math
import re
import shutil
from collections.abc import AsyncIterator, Iterator
from pathlib import PurePath
from typing import Any, Literal

import anyio
from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse
from pydantic import BaseModel
from starlette.datastructures import UploadFile

from ..motion import FlowdirError
from ..video.options import AnalysisOptions, OptionError, check_in_frame, check_line_in_frame
from . import uploads
from .errors import ApiError, error_responses
from .jobs import Job, JobManager, QueueFull, UnreadableJob
from .store import dumps
from .uploads import manager as _manager
from .uploads import save_upload
from .uploads import too_large as too_large  # app.py: api_jobs.too_large

__all__ = ["router"]

router = APIRouter(prefix="/api/v1/jobs", tags=["jobs"])

_FILE = re.compile(r"^[a-z0-9_-]{1,40}\.[a-z0-9]{1,5}$")
_RESERVED_OPTIONS = {"path", "progress", "cancel", "outdir", "filename"}
_SSE_POLL_S = 0.25
_SSE_KEEPALIVE_S = 15.0
_RETRY_AFTER_S = 30  # what a 429 asks a client to wait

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


class JobModel(BaseModel):
    """A job as the API shows it."""

    id: str
    state: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    done: bool
    progress: float
    message: str
    error: str | None
    filename: str
    options: dict[str, Any]
    created: str | None
    started: str | None
    finished: str | None


class UnreadableModel(BaseModel):
    id: str
    error: str


class JobList(BaseModel):
    jobs: list[JobModel]
    unreadable: list[UnreadableModel]


def _busy(exc: QueueFull) -> ApiError:
    return ApiError(429, str(exc), None, {"Retry-After": str(_RETRY_AFTER_S)})


def _job(request: Request, job_id: str) -> Job:
    try:
        job = _manager(request).get(job_id)
    except UnreadableJob as exc:
        why = f"{exc}; DELETE /api/v1/jobs/{job_id} removes it"
        raise ApiError(409, why, "job_id") from None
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
    except (ValueError, RecursionError) as exc:  # a number of > 4300 digits, deep nesting
        raise ApiError(422, f"options cannot be read ({exc})"[:300], "options") from None
    if not isinstance(value, dict):
        raise ApiError(422, "options must be a JSON object of keyword options", "options")
    where = _not_finite(value)  # Infinity, NaN, 1e309: Python's json reads them, JSON has none
    if where is not None:
        path, got = where
        field = "options." + path.split(".")[0].split("[")[0]
        raise ApiError(422, f"options.{path} must be a finite number; got {got}", field)
    bad = _RESERVED_OPTIONS & set(value)
    if bad:
        raise ApiError(422, f"options may not set {', '.join(sorted(bad))}", "options")
    return value


def _not_finite(value: Any, path: str = "") -> tuple[str, str] | None:
    """Where in ``value`` a non-finite number is (``roi[0]``, ``end``), and what it is."""
    if isinstance(value, float) and not math.isfinite(value):
        return path, json.dumps(value)
    if isinstance(value, dict):
        items: Any = ((f"{path}.{k}" if path else str(k), v) for k, v in value.items())
    elif isinstance(value, list):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(value))
    else:
        return None
    for where, v in items:
        found = _not_finite(v, where)
        if found is not None:
            return found
    return None


def _check_source(manager: JobManager, options: dict[str, Any], info: dict[str, Any]) -> None:
    """What needs the video itself: regions and lines in its frame, ``start`` before its end.

    Only for runners that check video options (``check_options``); the size and
    length are those the upload's probe found (:func:`flowdir.web.uploads.probe`).
    """
    if getattr(manager.runner, "check_options", None) is None or not info:
        return
    try:
        o = AnalysisOptions.parse({k: v for k, v in options.items() if k != "annotate"})
    except (OptionError, FlowdirError, TypeError, ValueError):
        return  # the runner's own check passed them: not ours to judge
    width, height = info.get("width"), info.get("height")
    if width and height:
        for region in o.regions:
            try:
                check_in_frame(region, (int(height), int(width)))
            except FlowdirError as exc:
                raise ApiError(422, str(exc), "options.roi") from None
        for line in o.lines:
            try:
                check_line_in_frame(line, (int(height), int(width)))
            except FlowdirError as exc:
                raise ApiError(422, str(exc), "options.line") from None
    duration = info.get("duration_s")
    if duration and o.start and o.start >= duration:
        raise ApiError(
            422,
            f"start ({o.start:g} s) is not before the end of the video ({duration:g} s)",
            "options.start",
        )


async def _info(dest: Any, filename: str, stored: Any, ref: Any) -> dict[str, Any]:
    """What the video holds (size, length), or {} when it cannot be read now."""
    if stored is not None:
        return dict(stored.info)
    if ref == uploads.SAMPLE_ID:
        return await run_in_threadpool(uploads.sample_info)
    try:
        return await run_in_threadpool(uploads.probe, dest, filename)
    except (FlowdirError, OSError):
        return {}  # not a video: the job fails, saying why (as documented)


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
        202: {"description": "The job, queued.", "model": JobModel},
        **error_responses(400, 404, 413, 422, 429),
    },
)
async def create_job(request: Request) -> JSONResponse:
    manager = _manager(request)
    try:  # before reading the body: refuse early rather than after a long upload
        manager.check_capacity()
    except QueueFull as exc:
        raise _busy(exc) from None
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
        _check_source(manager, options, await _info(dest, filename, stored, ref))
        job = manager.submit(
            dest, filename=filename, options=options, from_upload=stored and stored.id
        )
    except (QueueFull, ApiError) as exc:
        if stored is None:
            dest.unlink(missing_ok=True)
        raise _busy(exc) if isinstance(exc, QueueFull) else exc from None
    except KeyError:
        raise ApiError(404, uploads.gone(ref), "upload") from None
    return JSONResponse(
        job.to_dict(), status_code=202, headers={"Location": f"/api/v1/jobs/{job.id}"}
    )


@router.get(
    "",
    summary="All jobs, oldest first",
    responses={
        200: {
            "description": "`jobs`; `unreadable`: stored jobs that cannot be read "
            "(`id`, `error`), which DELETE removes.",
            "model": JobList,
        }
    },
)
async def list_jobs(request: Request) -> JSONResponse:
    bad: list[UnreadableJob] = []
    jobs = await run_in_threadpool(functools.partial(_manager(request).store.jobs, unreadable=bad))
    return JSONResponse(
        {
            "jobs": [j.to_dict() for j in jobs],
            "unreadable": [{"id": e.job_id, "error": str(e)} for e in bad],
        }
    )


@router.get(
    "/{job_id}",
    summary="A job's state and progress",
    responses={200: {"model": JobModel}, **error_responses(404, 409)},
)
async def get_job(request: Request, job_id: str) -> JSONResponse:
    return JSONResponse(_job(request, job_id).to_dict())


@router.post(
    "/{job_id}/rerun",
    status_code=202,
    summary="Run a finished job again (e.g. one the server stopped), on its stored file",
    responses={
        202: {"description": "The new job, queued.", "model": JobModel},
        **error_responses(404, 409, 429),
    },
)
async def rerun_job(request: Request, job_id: str) -> JSONResponse:
    """A new job with the same file and options; the old one stays as it is."""
    _job(request, job_id)
    try:
        job = _manager(request).rerun(job_id)
    except KeyError:
        raise ApiError(404, f"no job with id {job_id!r}", "job_id") from None
    except QueueFull as exc:
        raise _busy(exc) from None
    except ValueError as exc:
        raise ApiError(409, str(exc), "job_id") from None
    return JSONResponse(
        job.to_dict(), status_code=202, headers={"Location": f"/api/v1/jobs/{job.id}"}
    )


@router.get(
    "/{job_id}/events",
    summary="A job's state and progress as server-sent events",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}}, **error_responses(404, 409)},
)
async def job_events(request: Request, job_id: str) -> StreamingResponse:
    """``event: progress`` with the job as JSON whenever it changes; ``event: end`` last.

    When the server shuts down, the stream ends (``event: shutdown``) and the job
    is marked so that it can be run again (``POST /api/v1/jobs/{id}/rerun``).
    """
    first = _job(request, job_id)
    manager = _manager(request)

    async def stream() -> AsyncIterator[str]:
        last, quiet, job = None, 0.0, first
        while True:
            data = dumps(job.to_dict())
            if data != last:
                last, quiet = data, 0.0
                yield f"event: progress\ndata: {data}\n\n"
            elif quiet >= _SSE_KEEPALIVE_S:
                quiet = 0.0
                yield ": keep-alive\n\n"
            if job.done:
                yield f"event: end\ndata: {data}\n\n"
                return
            if manager.stopping:
                yield f"event: shutdown\ndata: {data}\n\n"
                return
            await asyncio.sleep(_SSE_POLL_S)
            quiet += _SSE_POLL_S
            if await request.is_disconnected():
                return
            try:
                job = manager.get(job_id)
            except UnreadableJob:
                job = None
            if job is None:  # deleted meanwhile
                yield f"event: end\ndata: {json.dumps({'id': job_id, 'state': 'deleted'})}\n\n"
                return

    return StreamingResponse(
        stream(), media_type="text/event-stream", headers={"Cache-Control": "no-store"}
    )


@router.get(
    "/{job_id}/results",
    summary="A finished job's results (JSON or CSV rows)",
    responses={
        200: {"content": {"application/json": {}, "text/csv": {}}},
        **error_responses(404, 409, 422),
    },
)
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
    responses={
        200: {"content": {"image/png": {}, "video/mp4": {}}},
        **error_responses(404, 409, 410),
    },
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


@router.delete(
    "/{job_id}",
    summary="Cancel a job, or delete a finished one",
    responses={
        200: {"description": "Deleted."},
        202: {"description": "Cancelled; it stops within seconds."},
        **error_responses(404),
    },
)
async def delete_job(request: Request, job_id: str) -> JSONResponse:
    """A queued or running job is cancelled (202); a finished one is deleted with its files.

    A stored job that cannot be read (see ``GET /api/v1/jobs``, ``unreadable``) is deleted.
    """
    manager = _manager(request)
    try:
        job = _job(request, job_id)
    except ApiError as exc:
        if exc.status == 409 and await run_in_threadpool(manager.store.delete, job_id):
            return JSONResponse({"id": job_id, "deleted": True})
        raise
    if job.done:
        await run_in_threadpool(manager.store.delete, job_id)
        return JSONResponse({**job.to_dict(), "deleted": True})
    job = manager.cancel(job_id) or job
    return JSONResponse({**job.to_dict(), "deleted": False}, status_code=202)
