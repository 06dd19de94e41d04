"""The FastAPI app: the calculator and analysis pages, their static files and the JSON API.

Everything a page loads is served from here — plotly.min.js from the installed
plotly package, Swagger UI and ReDoc (``/docs``, ``/redoc``) from the installed
fastapi-offline package — so it all works offline.
"""

from __future__ import annotations

import importlib.resources
import os
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import anyio
from fastapi import FastAPI
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .. import motion
from . import api_flow, api_jobs, api_motion, api_uploads
from .errors import ApiError, error_body, install_handlers
from .jobs import JobManager, JobStore, default_data_dir
from .video_job import analyze_video_runner

__all__ = ["DEFAULT_MAX_UPLOAD_MB", "DOCS_STATIC", "create_app", "plotly_js_path"]

STATIC = Path(__file__).with_name("static")
DEFAULT_MAX_UPLOAD_MB = 1024

# The page may load only what this server serves.
_CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; connect-src 'self'; font-src 'self'; object-src 'none'; "
    "base-uri 'none'; frame-ancestors 'none'; form-action 'self'"
)
_PAGE_HEADERS = {"Content-Security-Policy": _CSP, "X-Content-Type-Options": "nosniff"}
#: Where /docs and /redoc load Swagger UI's and ReDoc's files from.
DOCS_STATIC = "/static/docs"
_UPLOADS = {"/api/v1/jobs": 1, "/api/v1/uploads": 1, "/api/v1/flow": 2}  # files per request


def plotly_js_path() -> Path:
    """plotly.min.js as bundled in the installed ``plotly`` package."""
    path = Path(str(importlib.resources.files("plotly") / "package_data" / "plotly.min.js"))
    if not path.is_file():
        raise FileNotFoundError(f"plotly.min.js is not in the plotly package ({path})")
    return path


class _UploadLimit:
    """Refuse request bodies over ``limits[path]`` bytes with 413, even when chunked."""

    def __init__(self, app: ASGIApp, limits: dict[str, int], message: str) -> None:
        self.app, self.limits, self.message = app, limits, message

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        limit = self.limits.get(scope["path"]) if scope["type"] == "http" else None
        if limit is None or scope["method"] != "POST":
            await self.app(scope, receive, send)
            return
        for name, value in scope["headers"]:
            if name == b"content-length" and value.isdigit() and int(value) > limit:
                await self._refuse(scope, receive, send)
                return
        seen = 0

        async def counted() -> Message:
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > limit:
                raise ApiError(413, self.message, "file")
            return message

        await self.app(scope, counted, send)

    async def _refuse(self, scope: Scope, receive: Receive, send: Send) -> None:
        body = error_body(413, self.message, "file")
        await JSONResponse(body, status_code=413, headers={"Connection": "close"})(
            scope, receive, send
        )


_FORM_SLACK = 64 * 1024  # multipart headers and the options field around the file


def create_app(
    *,
    data_dir: str | os.PathLike[str] | None = None,
    runner: Callable[..., Any] | None = None,
    max_upload_mb: float = DEFAULT_MAX_UPLOAD_MB,
    job_workers: int = 1,
    max_waiting_jobs: int = 16,
    keep_days: float = 7.0,
    flow_workers: int = 2,
) -> FastAPI:
    """The flowdir web app.

    Parameters
    ----------
    data_dir : path, optional
        Where jobs, results and uploads are kept (default: :func:`default_data_dir`).
    runner : callable, optional
        What a job runs (see :class:`flowdir.web.jobs.Runner`); default
        :func:`~flowdir.web.video_job.analyze_video_runner`.
    max_upload_mb : float
        Largest upload accepted (a video, or the two images of ``/api/v1/flow``), MiB.
    job_workers : int
        Jobs that run at once; more wait in a queue.
    max_waiting_jobs : int
        Jobs that may wait before uploads are refused with 429.
    keep_days : float
        Finished jobs, their results and uploads are deleted after this many days.
    flow_workers : int
        Image pairs of ``POST /api/v1/flow`` computed at once; more wait.
    """
    store = JobStore(default_data_dir() if data_dir is None else data_dir)
    jobs = JobManager(
        store,
        analyze_video_runner if runner is None else runner,
        workers=job_workers,
        max_waiting=max_waiting_jobs,
        keep_s=keep_days * 86400.0,
    )

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        jobs.start()
        try:
            yield
        finally:
            jobs.shutdown()
            store.close()

    app = FastAPIOffline(  # FastAPI, with /docs and /redoc served from local files
        title="flowdir",
        summary="Which way things move and how fast: direction, velocity and speed.",
        version=_version(),
        lifespan=lifespan,
        static_url=DOCS_STATIC,
        favicon_url="/static/favicon.svg",
    )
    limit = int(max_upload_mb * 2**20)
    app.state.jobs = jobs
    app.state.max_upload_mb = max_upload_mb
    app.state.flow_limiter = anyio.CapacityLimiter(flow_workers)
    app.add_middleware(
        _UploadLimit,
        limits={path: n * limit + _FORM_SLACK for path, n in _UPLOADS.items()},
        message=api_jobs.too_large(max_upload_mb),
    )
    install_handlers(app)
    app.include_router(api_motion.router)
    app.include_router(api_flow.router)
    app.include_router(api_uploads.router)
    app.include_router(api_jobs.router)

    about: dict[str, Any] = {}

    @app.get("/api/v1/info", tags=["calculator"], summary="What this server offers")
    async def info() -> JSONResponse:
        if not about:  # the same for the server's life: made once
            about.update(
                version=app.version,
                references={
                    k: {"label": r.label, **api_motion.reference_screen(k)}
                    for k, r in motion.REFERENCES.items()
                },
                y_axes=list(motion.Y_AXES),
                ranges=list(motion.ANGLE_RANGES),
                methods=_methods(),
                max_upload_bytes=limit,
            )
        return JSONResponse(about)

    plotly_js = plotly_js_path()

    @app.get("/", include_in_schema=False)
    async def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers=_PAGE_HEADERS)

    @app.get("/analyze", include_in_schema=False)
    async def analyze() -> FileResponse:
        return FileResponse(STATIC / "analyze.html", headers=_PAGE_HEADERS)

    @app.get("/static/vendor/plotly.min.js", include_in_schema=False)
    async def plotly() -> FileResponse:
        return FileResponse(plotly_js, media_type="text/javascript")

    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    return app


def _methods() -> list[dict[str, Any]]:
    """The registered methods, presets first, with their stored measurements."""
    from ..estimators import measured, methods

    out = []
    for m in methods():
        row = measured(m.name)
        out.append(
            {
                "name": m.name,
                "summary": m.summary,
                "family": m.family,
                "measured": None if row is None else {"epe": row.epe, "ae": row.ae, "ms": row.ms},
            }
        )
    return out


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("flowdir")
    except PackageNotFoundError:
        return "0"
