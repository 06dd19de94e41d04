"""``flowdir batch``: many videos on Dask into a Parquet dataset, its progress bars and report."""

from __future__ import annotations

import json
import sys
from typing import Any

import click

from .common import _analysis_options, _fmt, _object_options, _video_options, cli


@cli.command()
@click.argument("inputs", nargs=-1, required=True)
@click.option(
    "--out",
    required=True,
    type=click.Path(file_okay=False),
    help="Dataset folder (Parquet: rows/, events/, objects/, counts/, summary/). Re-run to resume.",
)
@click.option("--scheduler", metavar="ADDRESS", help="A running Dask cluster: tcp://host:8786.")
@click.option("--workers", type=int, help="Local worker processes [default: one per core].")
@click.option(
    "--chunk-seconds",
    type=float,
    help="Split videos into chunks of at least this many seconds, analysed in parallel.",
)
@click.option(
    "--method", default="fast", show_default=True, help="Preset or method (see 'flowdir methods')."
)
@click.option("--fps", type=float, help="Frame rate of image folders (each is one sequence).")
@_analysis_options
@_object_options
@click.option("--json", "as_json", is_flag=True, help="Print the summaries as JSON.")
@click.option("--quiet", is_flag=True, help="No progress bar or dashboard link.")
def batch(
    inputs: tuple[str, ...],
    out: str,
    scheduler: str | None,
    workers: int | None,
    chunk_seconds: float | None,
    method: str,
    fps: float | None,
    step: int,
    resize: float | None,
    reference: str,
    rois: tuple[str, ...],
    grid: str | None,
    expects: tuple[str, ...],
    alert_after: float,
    hysteresis: float,
    camera: str,
    compensate: bool,
    smooth: int,
    m_per_px: float | None,
    calibrate: str | None,
    noise_floor: float | None,
    min_area: float,
    min_speed: float,
    lines: tuple[str, ...],
    no_objects: bool,
    count_bin: float,
    as_json: bool,
    quiet: bool,
) -> None:
    """Many videos on Dask into a Parquet dataset; re-running resumes.

    INPUTS are video files, folders (searched recursively), globs, or manifest
    CSVs with per-video options (see docs/batch.md). Exit code 1 when some videos
    failed (their summary rows say why), 2 for a bad command line.

    Objects (tracks; on unless --no-objects) and --line counts go to the objects/
    and counts/ tables; such a video runs as one chunk whatever --chunk-seconds
    (tracks cannot span chunks).

    \b
    Example:  flowdir batch clips/ --out dataset --expect 0±45 --chunk-seconds 60
    Objects:  flowdir batch clips/ --out dataset --line L1=0,216,767,216
    """
    from .. import batch as batch_mod

    options = _video_options(click.get_current_context().params)
    bar = None
    show = not quiet and sys.stderr.isatty()

    def dashboard(link: str) -> None:
        if not quiet:
            click.echo(f"flowdir: Dask dashboard {link}", err=True)

    def progress(p: Any) -> None:
        nonlocal bar
        if not show:
            return
        if bar is None:
            bar = _BatchBar()
        bar.update(p)

    try:
        result = batch_mod.run(
            inputs,
            options,
            out=out,
            scheduler=scheduler,
            workers=workers,
            chunk_seconds=chunk_seconds,
            progress=progress,
            on_dashboard=dashboard,
            on_notice=lambda msg: click.echo(msg, err=True),
        )
    except KeyboardInterrupt:
        click.echo(
            "flowdir: interrupted; what was finished is kept: run the same command to resume",
            err=True,
        )
        raise click.exceptions.Exit(130) from None
    finally:
        if bar is not None:
            bar.stop()
    if as_json:
        click.echo(
            json.dumps(
                {
                    "out": str(result.out),
                    "computed": result.computed,
                    "skipped": result.skipped,
                    "videos": result.summaries,
                }
            )
        )
    else:
        _print_batch(result)
    if result.failed:
        raise click.exceptions.Exit(1)


class _BatchBar:
    """Two rich bars on stderr: videos and pairs (frames) done."""

    def __init__(self) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

        self.bar = Progress(
            TextColumn("{task.description:<6}"),
            BarColumn(),
            MofNCompleteColumn(),
            console=Console(stderr=True),
            transient=True,
        )
        self.videos = self.bar.add_task("videos", total=None)
        self.pairs = self.bar.add_task("frames", total=None)
        self.bar.start()

    def update(self, p: Any) -> None:
        self.bar.update(self.videos, completed=p.videos_done, total=p.videos_total)
        total = max(p.pairs_total, p.pairs_done) if p.pairs_total else None
        self.bar.update(self.pairs, completed=p.pairs_done, total=total)

    def stop(self) -> None:
        self.bar.stop()


def _print_batch(result: Any) -> None:
    rows = []
    for s in result.summaries:
        if s["status"] == "ok":
            d = s["dominant_direction_deg"]
            what = (
                "nothing moved"
                if d is None
                else f"{d:.1f}° {s['compass']}, {_fmt(s['speed'], 4)} {s['speed_unit']}"
            )
            if s["alerts"] is not None:
                what += f", {s['alerts']} alert{'s' * (s['alerts'] != 1)}"
            if s.get("tracks") is not None:
                what += f", {s['tracks']} track{'s' * (s['tracks'] != 1)}"
            if s.get("crossings") is not None:
                what += f", {s['crossings']} crossing{'s' * (s['crossings'] != 1)}"
        else:
            what = s["error"] or ""
        rows.append((s["video"], s["status"], str(s["pairs"] or 0), what))
    width = max(len(r[0]) for r in rows)
    for vid, status, pairs, what in rows:
        click.echo(f"{vid:<{width}}  {status:<5}  {pairs:>6} pairs  {what}")
    n = len(result.summaries)
    resumed = len(getattr(result, "resumed", ()))
    reused = getattr(result, "chunks_reused", 0)
    more = f", {resumed} resumed ({reused} chunk{'s' * (reused != 1)} reused)" if resumed else ""
    whole = len(getattr(result, "one_pass", ()))
    if whole:  # --chunk-seconds given, but tracks and line counts need one pass
        more += f", {whole} in one chunk (objects or lines need one pass; --no-objects to chunk)"
    tables = "rows/, events/, objects/, counts/, summary/"
    click.echo(
        f"{n} video{'s' * (n != 1)}: {len(result.computed) - resumed} analysed now{more}, "
        f"{len(result.skipped)} already done, {len(result.failed)} failed; "
        f"{result.pairs} pairs in {result.seconds:.1f} s → {result.out} ({tables})"
    )
