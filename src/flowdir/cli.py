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


# --- methods ------------------------------------------------------------------------


@cli.command("methods")
@click.option("--verbose", "-v", is_flag=True, help="Also list each method's parameters.")
def methods_cmd(verbose: bool) -> None:
    """The optical-flow methods and presets, with their measured accuracy and speed.

    EPE/AE: mean over the 8 Middlebury training pairs (gray, frame 10 → 11) of the
    mean endpoint error (px) and angular error (°); ms: median per pair.
    """
    from . import estimators

    rows = []
    for m in estimators.methods():
        meas = estimators.measured(m.name)
        rows.append(
            [
                m.name,
                m.family,
                "—" if meas is None else f"{meas.epe:.3f}",
                "—" if meas is None else f"{meas.ae:.2f}",
                "—" if meas is None else f"{meas.ms:,.0f}" if meas.ms >= 100 else f"{meas.ms:.1f}",
                m.summary,
            ]
        )
    header = ["method", "family", "EPE px", "AE °", "ms", "what it is"]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header) - 1)]
    for r in [header, *rows]:
        cells = [
            c.rjust(w) if 2 <= i <= 4 else c.ljust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=False))
        ]
        click.echo("  ".join([*cells, r[-1]]))
        if verbose and r is not header:
            m = estimators.get_method(r[0])
            for label, params in (("pipeline", m.fixed), ("parameters", m.defaults)):
                if params:
                    text = ", ".join(f"{k}={v!r}" for k, v in params.items())
                    click.echo(f"    {label}: {text}")
    meas = next((estimators.measured(m.name) for m in estimators.methods()), None)
    if meas is not None:
        click.echo(f"\nmeasured: {meas.note}\nreproduce: {meas.command}")


# --- bench ---------------------------------------------------------------------------


@cli.group()
def bench() -> None:
    """Benchmarks: accuracy against ground truth."""


@bench.command("accuracy")
@click.option(
    "--data",
    "data",
    multiple=True,
    type=click.Path(file_okay=False),
    help="Middlebury-layout folder (repeatable). Default: ../shared/data/middlebury "
    "from the repository root, or $FLOWDIR_MIDDLEBURY.",
)
@click.option(
    "--methods",
    "method_list",
    default="",
    help="Comma-separated method names (default: all; see 'flowdir methods').",
)
@click.option(
    "--synthetic/--no-synthetic",
    default=True,
    show_default=True,
    help="Also run the built-in synthetic suite (exact ground truth).",
)
@click.option(
    "--repeat",
    type=click.IntRange(1),
    default=3,
    show_default=True,
    help="Timed runs per pair (after one warm-up run).",
)
@click.option(
    "--csv",
    "csv_path",
    type=click.Path(dir_okay=False),
    help="Write one row per method and pair here.",
)
def bench_accuracy(
    data: tuple[str, ...], method_list: str, synthetic: bool, repeat: int, csv_path: str | None
) -> None:
    """EPE, angular and direction error and time per pair of each method.

    Direction error counts pixels whose true motion is at least 0.5 px.
    """
    from . import estimators, evaluate

    names = [n.strip() for n in method_list.split(",") if n.strip()] or estimators.method_names()
    for n in names:
        estimators.get_method(n)
    datasets = []
    if data:
        for d in data:
            datasets.append((str(d), evaluate.load_middlebury(evaluate.find_middlebury(d))))
    else:
        found = evaluate.find_middlebury()
        if found is None:
            click.echo(
                "Middlebury data not found (no shared/data/middlebury above the repository, "
                f"no ${evaluate.DATA_ENV}); skipping it — pass --data DIR.",
                err=True,
            )
        else:
            datasets.append((str(found), evaluate.load_middlebury(found)))
    if synthetic:
        datasets.append(("synthetic suite", evaluate.synthetic_suite()))
    if not datasets:
        raise FlowdirError("nothing to run: no Middlebury data and --no-synthetic")
    all_results = []
    for label, pairs in datasets:
        click.echo(f"running {len(names)} methods on {len(pairs)} pairs of {label} …", err=True)
        results = evaluate.benchmark(pairs, names, repeat=repeat)
        all_results += [(label, r) for r in results]
        click.echo(f"\n{label}\n")
        click.echo(evaluate.markdown_table(evaluate.summarize(results)))
    if csv_path is not None:
        try:
            f = open(csv_path, "w", newline="", encoding="utf-8")
        except OSError as exc:
            raise FlowdirError(f"--csv {csv_path}: cannot write ({exc.strerror})") from None
        with f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(["data", "sequence", "method", "epe_px", "ae_deg", "direction_deg", "ms"])
            for label, r in all_results:
                w.writerow(
                    [
                        label,
                        r.sequence,
                        r.method,
                        f"{r.epe:.6f}",
                        f"{r.ae:.6f}",
                        f"{r.direction:.6f}",
                        f"{r.ms:.3f}",
                    ]
                )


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
