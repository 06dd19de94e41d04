"""``flowdir serve``: the web app (calculator page and JSON API) under uvicorn."""

from __future__ import annotations

import gc

import click

from ..motion import FlowdirError
from .common import cli


@cli.command()
@click.option("--host", default="127.0.0.1", show_default=True, help="Address to listen on.")
@click.option("--port", type=click.IntRange(0, 65535), default=8000, show_default=True)
@click.option(
    "--data-dir",
    type=click.Path(file_okay=False),
    help="Where jobs, results and uploads are kept [default: $XDG_DATA_HOME/flowdir].",
)
@click.option(
    "--max-upload-mb",
    type=click.FloatRange(min=0, min_open=True),
    default=1024.0,
    show_default=True,
    help="Largest upload accepted, MiB.",
)
@click.option(
    "--jobs",
    "job_workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Jobs (e.g. video analyses) that run at once; others wait in a queue.",
)
@click.option(
    "--keep-days",
    type=click.FloatRange(min=0, min_open=True),
    default=7.0,
    show_default=True,
    help="Finished jobs and their files are deleted after this many days.",
)
@click.option(
    "--job-timeout",
    "job_timeout",
    type=click.FloatRange(min=0, min_open=True),
    default=3600.0,
    show_default=True,
    help="A job running longer than this many seconds is stopped (and fails, saying so).",
)
@click.option(
    "--log-level",
    type=click.Choice(["debug", "info", "warning", "error"]),
    default="info",
    show_default=True,
)
@click.option("--access-log/--no-access-log", default=True, show_default=True)
@click.option(
    "--loop",
    type=click.Choice(["auto", "asyncio", "uvloop"]),
    default="auto",
    show_default=True,
    help="Event loop (auto: uvloop when installed).",
)
@click.option(
    "--http",
    type=click.Choice(["auto", "h11", "httptools"]),
    default="auto",
    show_default=True,
    help="HTTP parser (auto: httptools when installed).",
)
def serve(
    host: str,
    port: int,
    data_dir: str | None,
    max_upload_mb: float,
    job_workers: int,
    keep_days: float,
    job_timeout: float,
    log_level: str,
    access_log: bool,
    loop: str,
    http: str,
) -> None:
    """The web app: the calculator page and the JSON API (docs at /docs).

    \b
    Example:  flowdir serve            # then open http://127.0.0.1:8000

    Ctrl-C (or SIGTERM) stops it within seconds: open event streams end, a running
    job stops and can be run again after the next start (POST /api/v1/jobs/ID/rerun).
    """
    import uvicorn

    from ..video import keep_freed_memory
    from ..web import create_app
    from ..web.jobs import StoreLocked

    if host not in ("127.0.0.1", "localhost", "::1"):
        click.echo(
            f"flowdir: warning: listening on {host}: the app has no login; "
            "anyone who can reach this address can use it and upload files",
            err=True,
        )
    try:
        app = create_app(
            data_dir=data_dir,
            max_upload_mb=max_upload_mb,
            job_workers=job_workers,
            keep_days=keep_days,
            job_timeout_s=job_timeout,
        )
    except (StoreLocked, OSError) as exc:
        raise FlowdirError(f"--data-dir: {exc}") from None
    if port:
        shown = f"[{host}]" if ":" in host else host
        click.echo(f"flowdir: open http://{shown}:{port} in a browser (Ctrl-C stops)", err=True)
    # The ~70,000 objects of the imports live as long as the server: out of the cyclic
    # GC's reach, its full collections stop pausing every request in flight for ~20 ms.
    gc.collect()
    gc.freeze()
    keep_freed_memory()  # its video jobs run the same pipeline as `flowdir video`
    config = uvicorn.Config(
        app,
        host=host,
        port=port,
        log_level=log_level,
        access_log=access_log,
        loop=loop,
        http=http,
        timeout_graceful_shutdown=_GRACE_S,  # a connection that lingers does not hold it up
    )
    _server_class()(config, app.state.jobs).run()


_GRACE_S = 3.0


def _server_class() -> type:
    import uvicorn

    class Server(uvicorn.Server):
        """uvicorn's server; a signal to stop first tells the jobs and event streams."""

        def __init__(self, config: uvicorn.Config, jobs: object) -> None:
            super().__init__(config)
            self.jobs = jobs

        def handle_exit(self, sig: int, frame: object) -> None:
            self.jobs.stop_soon()  # type: ignore[attr-defined]
            super().handle_exit(sig, frame)  # type: ignore[arg-type]

    return Server
