"""``flowdir calc``: velocity, speed and direction of one displacement or of a CSV of them."""

from __future__ import annotations

import csv
import json
import math
import sys
from collections.abc import Iterator
from typing import Any

import click
import numpy as np

from .. import motion
from ..motion import FlowdirError
from .common import _angle_options, _fmt, cli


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
        else (f"{_angle_text(r['direction_deg'], r['range'])}°{pm_d}")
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


def _angle_text(deg: float, angle_range: str) -> str:
    """``deg`` to two decimals as its range writes it: a tiny negative angle is
    ``0.00`` (not ``-0.00``), and rounding stays in the range (``-179.999`` in the
    signed range is ``180.00``, ``359.999`` in the unsigned one ``0.00``)."""
    v = round(float(deg), 2)
    if angle_range == "signed" and v <= -180:
        v += 360
    elif angle_range == "unsigned" and v >= 360:
        v -= 360
    return f"{v + 0.0:.2f}"  # + 0.0 turns -0.0 into 0.0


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
