"""The ``flowdir`` command line: parse, call the library, format. Nothing else."""

from __future__ import annotations

import csv
import json
import math
import sys
from collections.abc import Iterator
from typing import Any

import click
import numpy as np

from . import motion
from .motion import FlowdirError

REFERENCE_CHOICE = click.Choice(list(motion.REFERENCES))
Y_AXIS_CHOICE = click.Choice(list(motion.Y_AXES))
RANGE_CHOICE = click.Choice(list(motion.ANGLE_RANGES))


def _fmt(value: Any, digits: int = 6) -> str:
    """A number for people: up to ``digits`` significant digits, no float noise."""
    if value is None:
        return "—"
    v = float(value)
    if not math.isfinite(v):
        return "—"
    return f"{v:.{digits}g}"


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="flowdir")
def cli() -> None:
    """flowdir — which way things move and how fast, from displacements or optical flow."""


# --- calc ------------------------------------------------------------------------


def _angle_options(f: Any) -> Any:
    f = click.option(
        "--range",
        "angle_range",
        type=RANGE_CHOICE,
        default="signed",
        show_default=True,
        help="signed: (−180°, 180°]; unsigned: [0°, 360°).",
    )(f)
    f = click.option(
        "--y-axis",
        type=Y_AXIS_CHOICE,
        default="down",
        show_default=True,
        help="down: image coordinates (dy > 0 is down on screen); up: math.",
    )(f)
    f = click.option(
        "--reference",
        type=REFERENCE_CHOICE,
        default="right-ccw",
        show_default=True,
        help="Where 0° lies on screen and which way angles turn (up-cw = compass).",
    )(f)
    return f


@cli.command()
@click.option("--dx", type=float, help="Horizontal displacement, px (positive = right).")
@click.option("--dy", type=float, help="Vertical displacement, px (see --y-axis).")
@click.option("--dt", type=float, help="Time between the positions, s.")
@click.option("--fps", type=float, help="Frame rate, frames/s (instead of --dt).")
@_angle_options
@click.option("--sigma-px", type=float, help="1σ error of each displacement component, px.")
@click.option("--sigma-dt", type=float, help="1σ error of the time step, s.")
@click.option(
    "--noise-floor",
    type=float,
    default=0.0,
    show_default=True,
    help="Displacements this short (px) count as no motion.",
)
@click.option(
    "--csv",
    "csv_path",
    type=click.Path(dir_okay=False, allow_dash=True),
    help="Rows with columns dx, dy and dt or fps ('-' = stdin); CSV out on stdout.",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def calc(
    dx: float | None,
    dy: float | None,
    dt: float | None,
    fps: float | None,
    reference: str,
    y_axis: str,
    angle_range: str,
    sigma_px: float | None,
    sigma_dt: float | None,
    noise_floor: float,
    csv_path: str | None,
    as_json: bool,
) -> None:
    """Velocity, speed and direction of one displacement (or of every row of a CSV).

    \b
    Example:  flowdir calc --dx 15 --dy -8 --dt 0.04
    """
    opts = dict(
        reference=reference, y_axis=y_axis, angle_range=angle_range, noise_floor=noise_floor
    )
    if csv_path is not None:
        if dx is not None or dy is not None:
            raise FlowdirError("--csv reads dx and dy from the file; drop --dx/--dy")
        _calc_csv(csv_path, dt=dt, fps=fps, sigma_px=sigma_px, sigma_dt=sigma_dt, **opts)
        return
    for name, value in (("--dx", dx), ("--dy", dy)):
        if value is None:
            raise FlowdirError(f"{name} is required (a displacement in pixels)")
    m = motion.compute(dx, dy, dt=dt, fps=fps, sigma_px=sigma_px, sigma_dt=sigma_dt, **opts)
    out = m.to_dict()
    out.update(
        dx=dx, dy=dy, dt=None if m.per_frame else (dt if dt is not None else 1 / fps), fps=fps
    )
    if as_json:
        click.echo(json.dumps(out))
    else:
        _print_calc(out)


def _print_calc(r: dict[str, Any]) -> None:
    su = r["speed_unit"]
    pm_v = f" ± {_fmt(r['speed_sigma'], 3)}" if "speed_sigma" in r else ""
    pm_d = ""
    if r.get("direction_sigma_deg") is not None:
        pm_d = f" ± {_fmt(r['direction_sigma_deg'], 3)}°"
        if not r["direction_determined"]:
            pm_d += "  (not determined: displacement within 3σ of zero)"
    direction = (
        "undefined (no motion)"
        if r["direction_deg"] is None
        else (f"{r['direction_deg']:.2f}°{pm_d}")
    )
    time = "per frame (no --dt/--fps)" if r["dt"] is None else f"{_fmt(r['dt'])} s"
    rows = [
        ("input", f"dx {_fmt(r['dx'])} px, dy {_fmt(r['dy'])} px, dt {time}"),
        ("y axis", "down (image coordinates)" if r["y_axis"] == "down" else "up (math)"),
        ("vx", f"{_fmt(r['vx'])} {su}"),
        ("vy", f"{_fmt(r['vy'])} {su}"),
        ("speed", f"{_fmt(r['speed'])}{pm_v} {su}"),
        ("direction", direction),
        ("reference", f"{r['reference']} ({r['reference_label']})"),
        ("in words", r["description"]),
        ("compass", f"{r['compass']} / {r['compass16']}" if r["moving"] else "—"),
    ]
    click.echo("\n".join(f"{k:<10} {v}" for k, v in rows))


_CSV_BATCH = 65536


def _csv_rows(path: str) -> Iterator[tuple[int, dict[str, str]]]:
    try:
        f = sys.stdin if path == "-" else open(path, newline="", encoding="utf-8")
    except OSError as exc:
        raise FlowdirError(f"--csv {path}: cannot open ({exc.strerror})") from None
    with f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None:
            raise FlowdirError(f"{path}: the file is empty (expected a header dx,dy,dt or fps)")
        names = [n.strip() for n in reader.fieldnames]
        reader.fieldnames = names
        missing = [c for c in ("dx", "dy") if c not in names]
        if missing:
            raise FlowdirError(
                f"{path}: missing column(s) {', '.join(missing)}; header is {','.join(names)}"
            )
        for row in reader:
            yield reader.line_num, row


def _calc_csv(
    path: str,
    *,
    dt: float | None,
    fps: float | None,
    sigma_px: float | None,
    sigma_dt: float | None,
    **opts: Any,
) -> None:
    """Stream a CSV of displacements through the calculator, one batch at a time."""
    out = csv.writer(sys.stdout, lineterminator="\n")
    header_done = False
    batch: list[tuple[int, dict[str, str]]] = []

    def flush() -> None:
        nonlocal header_done
        cols = batch[0][1].keys()
        per_row_time = "dt" in cols or "fps" in cols
        arrays = {}
        for col in [c for c in ("dx", "dy", "dt", "fps") if c in cols]:
            vals = np.empty(len(batch))
            for i, (line, row) in enumerate(batch):
                try:
                    vals[i] = float(row[col])
                except (TypeError, ValueError):
                    raise FlowdirError(
                        f"{path}:{line}: column {col}: {row[col]!r} is not a number"
                    ) from None
            arrays[col] = vals
        if per_row_time and (dt is not None or fps is not None):
            raise FlowdirError(
                f"{path} has a {'dt' if 'dt' in cols else 'fps'} column; drop --dt/--fps"
            )
        t = {"dt": arrays.get("dt", dt), "fps": arrays.get("fps", fps)}
        try:
            m = motion.compute(
                arrays["dx"], arrays["dy"], sigma_px=sigma_px, sigma_dt=sigma_dt, **t, **opts
            )
        except FlowdirError as exc:
            raise _bad_row(path, batch, arrays, t) or exc from None
        names = ["dx", "dy", "vx", "vy", "speed", "direction_deg", "moving", "compass"]
        cols_out = [
            arrays["dx"],
            arrays["dy"],
            m.vx,
            m.vy,
            m.speed,
            motion.to_degrees(m.direction, m.units),
            m.moving,
            motion.compass(m.direction, reference=m.reference, units=m.units),
        ]
        if m.speed_sigma is not None:
            names += ["speed_sigma", "direction_sigma_deg", "direction_determined"]
            cols_out += [
                np.broadcast_to(m.speed_sigma, m.speed.shape),
                np.broadcast_to(motion.to_degrees(m.direction_sigma, m.units), m.speed.shape),
                m.determined,
            ]
        if not header_done:
            out.writerow(
                [*names[:2], *[c for c in ("dt", "fps") if c in cols], *names[2:], "speed_unit"]
            )
            header_done = True
        time_cols = [arrays[c] for c in ("dt", "fps") if c in cols]
        text = [_column_text(c) for c in cols_out[:2] + time_cols + cols_out[2:]]
        unit = m.speed_unit
        out.writerows(zip(*text, [unit] * len(batch), strict=True))
        batch.clear()

    for item in _csv_rows(path):
        batch.append(item)
        if len(batch) == _CSV_BATCH:
            flush()
    if batch:
        flush()


def _column_text(col: Any) -> list[str]:
    arr = np.asarray(col)
    if arr.dtype == bool:
        return ["true" if v else "false" for v in arr]
    if arr.dtype.kind in "US":
        return arr.tolist()
    return ["" if not math.isfinite(v) else repr(round(v, 9)) for v in arr.tolist()]


def _bad_row(
    path: str, batch: list[tuple[int, dict[str, str]]], arrays: dict[str, Any], t: dict[str, Any]
) -> FlowdirError | None:
    """The error of the first row the calculator rejects, with its CSV line number."""
    for i, (line, _row) in enumerate(batch):
        try:
            motion.compute(
                arrays["dx"][i],
                arrays["dy"][i],
                **{k: (v[i] if isinstance(v, np.ndarray) else v) for k, v in t.items()},
            )
        except FlowdirError as exc:
            return FlowdirError(f"{path}:{line}: {exc}")
    return None


# --- serve -----------------------------------------------------------------------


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
    "--log-level",
    type=click.Choice(["debug", "info", "warning", "error"]),
    default="info",
    show_default=True,
)
@click.option("--access-log/--no-access-log", default=True, show_default=True)
def serve(
    host: str,
    port: int,
    data_dir: str | None,
    max_upload_mb: float,
    job_workers: int,
    keep_days: float,
    log_level: str,
    access_log: bool,
) -> None:
    """The web app: the calculator page and the JSON API (docs at /docs).

    \b
    Example:  flowdir serve            # then open http://127.0.0.1:8000
    """
    import uvicorn

    from .web import create_app
    from .web.jobs import StoreLocked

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
        )
    except (StoreLocked, OSError) as exc:
        raise FlowdirError(f"--data-dir: {exc}") from None
    if port:
        shown = f"[{host}]" if ":" in host else host
        click.echo(f"flowdir: open http://{shown}:{port} in a browser (Ctrl-C stops)", err=True)
    uvicorn.run(app, host=host, port=port, log_level=log_level, access_log=access_log)


# --- entry point -------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    """Run the CLI. Bad input: one line on stderr and exit code 2."""
    try:
        cli.main(args=argv, prog_name="flowdir", standalone_mode=False)
    except FlowdirError as exc:
        click.echo(f"flowdir: error: {exc}", err=True)
        return 2
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.Abort:
        click.echo("flowdir: interrupted", err=True)
        return 130
    except click.ClickException as exc:
        click.echo(f"flowdir: error: {exc.format_message()}", err=True)
        return exc.exit_code
    except (BrokenPipeError, KeyboardInterrupt):
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
