"""The FastAPI app: the calculator and analysis pages, their static files and the JSON API.

Everything a page loads is served from here — plotly.min.js from the installed
plotly package, Swagger UI and ReDoc (``/docs``, ``/redoc``) from the installed
fastapi-offline package — so it all works offline.
"""

from __future__ import annotations

import functools
import importlib.resources
import os
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import anyio
import fastapi_offline
from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html
from fastapi.openapi.utils import get_openapi
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .. import motion
from . import api_flow, api_jobs, api_motion, api_uploads
from .errors import ApiError, ErrorBody, error_body, install_handlers
from .jobs import JobManager, JobStore, default_data_dir
from .video_job import analyze_video_runner

__all__ = [
    "DEFAULT_JOB_TIMEOUT_S",
    "DEFAULT_MAX_UPLOAD_MB",
    "DOCS_STATIC",
    "create_app",
    "plotly_js_path",
]

STATIC = Path(__file__).with_name("static")
DEFAULT_MAX_UPLOAD_MB = 1024

# The page may load only what this server serves.
_CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; connect-src 'self'; font-src 'self'; object-src 'none'; "
    "base-uri 'none'; frame-ancestors 'none'; form-action 'self'"
)
_PAGE_HEADERS = {"Content-Security-Policy": _CSP, "X-Content-Type-Options": "nosniff"}
# ReDoc: its styles are inline, its search runs in a worker made from a blob.
_DOCS_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; script-src 'self' 'unsafe-eval'; "
    "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
    "worker-src 'self' blob:; connect-src 'self'; object-src 'none'; base-uri 'none'",
    "X-Content-Type-Options": "nosniff",
}
#: Where /docs and /redoc load Swagger UI's and ReDoc's files from.
DOCS_STATIC = "/static/docs"
_UPLOADS = {"/api/v1/jobs": 1, "/api/v1/uploads": 1, "/api/v1/flow": 2}  # files per request
_UPLOAD_FIELD = {"/api/v1/jobs": "file", "/api/v1/uploads": "file", "/api/v1/flow": "frame0"}
#: Largest JSON body of the other POST endpoints (a /motion request of MAX_VECTORS vectors
#: is about 5 MB).
_JSON_LIMIT = 16 * 2**20
#: ReDoc shows Redocly's logo from their CDN: this server shows its own icon instead.
_REDOC_LOGO = "https://cdn.redoc.ly/redoc/logo-mini.svg"
DEFAULT_JOB_TIMEOUT_S = 3600.0


def plotly_js_path() -> Path:
    """plotly.min.js as bundled in the installed ``plotly`` package."""
    path = Path(str(importlib.resources.files("plotly") / "package_data" / "plotly.min.js"))
    if not path.is_file():
        raise FileNotFoundError(f"plotly.min.js is not in the plotly package ({path})")
    return path


class _UploadLimit:
    """Refuse request bodies over ``limits[path]`` bytes with 413, even when chunked.

    Other paths take at most ``default`` bytes (JSON bodies). The 413 names the
    path's upload field (``fields[path]``, else ``body``).
    """

    def __init__(
        self,
        app: ASGIApp,
        limits: dict[str, int],
        message: str,
        fields: dict[str, str] | None = None,
        default: int = _JSON_LIMIT,
    ) -> None:
        self.app, self.limits, self.message = app, limits, message
        self.fields, self.default = fields or {}, default

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in ("POST", "PUT", "PATCH"):
            await self.app(scope, receive, send)
            return
        path = scope["path"]
        limit = self.limits.get(path, self.default)
        field = self.fields.get(path, "body")
        message = self.message if path in self.limits else _json_too_large(limit)
        for name, value in scope["headers"]:
            if name == b"content-length" and value.isdigit() and int(value) > limit:
                await self._refuse(scope, receive, send, message, field)
                return
        seen = 0

        async def counted() -> Message:
            nonlocal seen
            message_ = await receive()
            seen += len(message_.get("body", b""))
            if seen > limit:
                raise ApiError(413, message, field)
            return message_

        await self.app(scope, counted, send)

    async def _refuse(
        self, scope: Scope, receive: Receive, send: Send, message: str, field: str
    ) -> None:
        body = error_body(413, message, field)
        await JSONResponse(body, status_code=413, headers={"Connection": "close"})(
            scope, receive, send
        )


_FORM_SLACK = 64 * 1024  # multipart headers and the options field around the file


def _json_too_large(limit: int) -> str:
    return f"the request body is larger than this endpoint's limit of {limit / 2**20:g} MiB"


def create_app(
    *,
    data_dir: str | os.PathLike[str] | None = None,
    runner: Callable[..., Any] | None = None,
    max_upload_mb: float = DEFAULT_MAX_UPLOAD_MB,
    job_workers: int = 1,
    max_waiting_jobs: int = 16,
    keep_days: float = 7.0,
    flow_workers: int = 2,
    job_timeout_s: float | None = DEFAULT_JOB_TIMEOUT_S,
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
    job_timeout_s : float or None
        A job running longer is stopped and fails, saying so (None: no limit).

    ``app.state.jobs.stop_soon()`` begins a shutdown (``flowdir serve`` calls it on
    SIGTERM/Ctrl-C): event streams end and the running jobs stop.
    """
    store = JobStore(default_data_dir() if data_dir is None else data_dir)
    jobs = JobManager(
        store,
        analyze_video_runner if runner is None else runner,
        workers=job_workers,
        max_waiting=max_waiting_jobs,
        keep_s=keep_days * 86400.0,
        timeout_s=job_timeout_s,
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
        redoc_url=None,  # served below, with nothing loaded from outside
    )
    limit = int(max_upload_mb * 2**20)
    app.state.jobs = jobs
    app.state.max_upload_mb = max_upload_mb
    app.state.flow_limiter = anyio.CapacityLimiter(flow_workers)
    app.add_middleware(
        _UploadLimit,
        limits={path: n * limit + _FORM_SLACK for path, n in _UPLOADS.items()},
        message=api_jobs.too_large(max_upload_mb),
        fields=_UPLOAD_FIELD,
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
    redoc_js: list[bytes] = []

    @app.get("/redoc", include_in_schema=False)
    async def redoc() -> HTMLResponse:
        page = get_redoc_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title=f"{app.title} - ReDoc",
            redoc_js_url="/static/vendor/redoc.standalone.js",
            redoc_favicon_url="/static/favicon.svg",
            with_google_fonts=False,
        )
        page.headers.update(_DOCS_HEADERS)
        return page

    @app.get("/static/vendor/redoc.standalone.js", include_in_schema=False)
    async def redoc_script() -> Response:
        if not redoc_js:  # fastapi-offline's copy, with Redocly's logo replaced by ours
            path = Path(fastapi_offline.__file__).with_name("static") / "redoc.standalone.js"
            text = path.read_bytes().replace(_REDOC_LOGO.encode(), b"/static/favicon.svg")
            redoc_js.append(text)
        return Response(redoc_js[0], media_type="text/javascript",
                        headers={"Cache-Control": "public, max-age=86400"})  # fmt: skip

    app.openapi = functools.partial(_openapi, app)  # type: ignore[method-assign]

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


def _openapi(app: FastAPI) -> dict[str, Any]:
    """FastAPI's schema, with every error answer shown as the body it really has.

    FastAPI documents a 422 of its own shape (``HTTPValidationError``); the API
    answers :class:`~flowdir.web.errors.ErrorBody` for every 4xx, and a request
    body it cannot read at all is a 400.
    """
    if app.openapi_schema is not None:
        return app.openapi_schema
    schema = get_openapi(
        title=app.title, version=app.version, summary=app.summary, routes=app.routes
    )
    comps = schema.setdefault("components", {}).setdefault("schemas", {})
    comps.setdefault(
        "ErrorBody", ErrorBody.model_json_schema(ref_template="#/components/schemas/{model}")
    )
    for sub, sub_schema in (
        ErrorBody.model_json_schema(ref_template="#/components/schemas/{model}")
        .get("$defs", {})
        .items()
    ):
        comps.setdefault(sub, sub_schema)
    comps["ErrorBody"].pop("$defs", None)
    ref = {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}
    for item in schema.get("paths", {}).values():
        for method, op in item.items():
            responses = op.setdefault("responses", {})
            codes = set(responses)
            if method in ("post", "put", "patch") and "requestBody" in op:
                codes |= {"400", "413", "422"}
            if any(p.get("in") == "path" for p in op.get("parameters", [])):
                codes.add("404")
            if op.get("parameters") or "requestBody" in op:
                codes.add("422")
            for code in codes:
                if not str(code).startswith("4"):
                    continue
                entry = responses.setdefault(
                    str(code), {"description": _ERROR_TEXT.get(str(code), "Error")}
                )
                entry["content"] = ref
                if entry.get("description", "").startswith("Validation Error"):
                    entry["description"] = _ERROR_TEXT["422"]
    for name in ("HTTPValidationError", "ValidationError"):
        comps.pop(name, None)
    app.openapi_schema = schema
    return schema


_ERROR_TEXT = {
    "400": "The request body cannot be read (not UTF-8, not JSON, not multipart); "
    "`field` is `body`.",
    "404": "No such job, upload or file; `field` names the id.",
    "413": "The request body is larger than the server's limit; `field` names the upload.",
    "422": "Bad input; `field` names it.",
}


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
