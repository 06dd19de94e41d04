"""``flowdir video``: direction and speed over time for one video, its progress bar and report."""

from __future__ import annotations

import json
import sys
from typing import Any

import click

from ..motion import FlowdirError
from .common import (
    _analysis_options,
    _flag_message,
    _fmt,
    _object_options,
    _video_options,
    cli,
)


@cli.command()
@click.argument("source")
@click.option(
    "--method", default="fast", show_default=True, help="Preset or method (see 'flowdir methods')."
)
@click.option("--fps", type=float, help="Frame rate of an image sequence (folder or glob).")
@click.option("--start", type=float, help="Start at this time, s.")
@click.option("--end", type=float, help="Stop at this time, s.")
@click.option("--max-frames", type=int, help="Stop after this many frames.")
@_analysis_options
@click.option("--out", type=click.Path(dir_okay=False), help="Rows: .csv, .jsonl or .parquet.")
@click.option("--events", type=click.Path(dir_okay=False), help="Alerts: .csv/.jsonl/.parquet.")
@click.option("--annotate", type=click.Path(dir_okay=False), help="Annotated video (.mp4).")
@click.option("--plot", type=click.Path(dir_okay=False), help="Timeline picture (.png).")
@_object_options(
    outputs=(
        click.option(
            "--objects",
            "objects_out",
            type=click.Path(dir_okay=False),
            help="Object rows (per track, per pair; source pixels, px/s): .csv/.jsonl/.parquet.",
        ),
        click.option(
            "--counts",
            "counts_out",
            type=click.Path(dir_okay=False),
            help="Line counts and flux per --count-bin seconds: .csv/.jsonl/.parquet.",
        ),
    )
)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def video(
    source: str,
    method: str,
    fps: float | None,
    start: float | None,
    end: float | None,
    step: int,
    resize: float | None,
    max_frames: int | None,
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
    out: str | None,
    events: str | None,
    annotate: str | None,
    plot: str | None,
    noise_floor: float | None,
    min_area: float,
    min_speed: float,
    lines: tuple[str, ...],
    no_objects: bool,
    objects_out: str | None,
    counts_out: str | None,
    count_bin: float,
    as_json: bool,
    quiet: bool,
) -> None:
    """Direction and speed over time for a video, an image sequence or a camera.

    Positions, sizes and speeds (--roi, --line, --min-area, --min-speed,
    --noise-floor, --m-per-px, the rows' boxes and speeds) are in the source's
    pixels whatever --scale the frames are processed at.

    \b
    Example:  flowdir video traffic.mp4 --expect 0±45 --out rows.csv --events alerts.csv
    Objects:  flowdir video cars.mp4 --line L1=0,216,767,216 --objects obj.csv --counts n.csv
    """
    from ..video import OptionError, analyze_video, keep_freed_memory

    keep_freed_memory()
    options = _video_options(click.get_current_context().params)
    progress, bar = _progress(quiet)
    try:
        result = analyze_video(
            source,
            options,
            out=out,
            events=events,
            annotate=annotate,
            plot=plot,
            objects_out=objects_out,
            counts_out=counts_out,
            keep_rows=False,
            progress=progress,
        )
    except OptionError as exc:  # --plot x.gif, a --roi outside the frame: named as flags
        raise FlowdirError(_flag_message(exc.field, str(exc))) from None
    finally:
        if bar is not None:
            bar.stop()
    s = result.summary
    if as_json:
        click.echo(json.dumps(s))
    else:
        _print_video(
            s,
            out=out,
            events=events,
            annotate=annotate,
            plot=plot,
            objects=objects_out,
            counts=counts_out,
        )
    for w in s.get("warnings") or ():  # frames skipped or retimed, --expect normalised
        click.echo(f"flowdir: warning: {w}", err=True)
    if result.problem:
        click.echo(f"flowdir: warning: {result.problem}; the results before it are kept", err=True)
        raise click.exceptions.Exit(1)
    if s.get("stopped") == "interrupted":
        raise click.exceptions.Exit(130)


def _progress(quiet: bool) -> tuple[Any, Any]:
    """A rich progress bar on a terminal (stderr), nothing otherwise."""
    if quiet or not sys.stderr.isatty():
        return None, None
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    bar = Progress(
        TextColumn("pairs"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[fps]:.0f} pairs/s"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    )
    task = bar.add_task("video", total=None, fps=0.0)
    bar.start()
    import time

    t0 = time.perf_counter()

    def update(done: int, total: int | None) -> None:
        bar.update(
            task, completed=done, total=total, fps=done / max(time.perf_counter() - t0, 1e-9)
        )

    return update, bar


def _print_video(s: dict[str, Any], **files: str | None) -> None:
    d = s["dominant_direction_deg"]
    su = s["speed_unit"]
    sectors = ", ".join(f"{k} {100 * v:.0f}%" for k, v in s["sectors"].items() if v >= 0.005)
    speed = f"median {_fmt(s['speed'], 4)} {su}, p90 {_fmt(s['speed_p90'], 4)}"
    if s.get("speed_m_s") is not None:
        speed += f" ({_fmt(s['speed_m_s'], 3)} m/s, {_fmt(s['speed_km_h'], 3)} km/h)"
    rows = [
        (
            "source",
            f"{s['source']} ({s['pairs']} pairs, {s['duration_s']:.2f} s, "
            f"{_fmt(s['fps_processed'], 3)} pairs/s, method {s['method']})",
        ),
        (
            "direction",
            "undefined (nothing moved)"
            if d is None
            else f"{d:.1f}° ({s['reference']}, {s['compass']}), "
            f"coherence {_fmt(s['coherence'], 3)}",
        ),
        ("speed", speed),
        ("time in", sectors or "—"),
        ("still", _still_text(s)),
        ("alerts", str(s["alerts"]) + _object_alerts(s)),
    ]
    if s.get("streams"):
        rows.append(("streams", str(s["streams"])))
    if (s.get("objects") or {}).get("on", True):
        rows.append(("tracks", str(len(s.get("tracks") or []))))
    for ln in s.get("lines") or []:
        counts = ", ".join(
            f"{c['count']} heading {_fmt(c['heading_deg'], 4)}°" for c in ln["crossings"]
        )
        rows.append((f"line {ln['name']}", counts))
    if s.get("stopped"):
        rows.append(("stopped", f"{s['stopped']}: the results so far are kept"))
    rows += [("wrote", f) for f in files.values() if f]
    click.echo("\n".join(f"{k:<10} {v}" for k, v in rows))


def _still_text(s: dict[str, Any]) -> str:
    still, total = s.get("still_s"), s.get("duration_s") or 0.0
    if still is None:
        return "—"
    share = f" ({100 * still / total:.0f}%)" if total > 0 else ""
    return f"{_fmt(still, 4)} s{share} with nothing moving"


def _object_alerts(s: dict[str, Any]) -> str:
    n = s.get("object_alerts") or 0
    return f" (and {n} per-object)" if n else ""
