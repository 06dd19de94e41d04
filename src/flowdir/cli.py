"""The ``flowdir`` command line: parse, call the library, format. Nothing else."""

from __future__ import annotations

import csv
import gc
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path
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


# --- pair ------------------------------------------------------------------------------


def _time_options(f: Any) -> Any:
    f = click.option("--fps", type=float, help="Frame rate, frames/s (instead of --dt).")(f)
    f = click.option("--dt", type=float, help="Seconds between the two frames.")(f)
    return f


CAMERA_CHOICE = click.Choice(["affine", "homography", "none"])


@cli.command()
@click.argument("frame0", type=click.Path(dir_okay=False))
@click.argument("frame1", type=click.Path(dir_okay=False))
@_time_options
@click.option(
    "--method",
    default="balanced",
    show_default=True,
    help="Preset or method (see 'flowdir methods').",
)
@click.option(
    "--reference",
    type=REFERENCE_CHOICE,
    default="right-ccw",
    show_default=True,
    help="Where 0° lies on screen and which way angles turn.",
)
@click.option(
    "--y-axis",
    type=Y_AXIS_CHOICE,
    default="down",
    show_default=True,
    help="Sign convention of vy in the output (directions are on screen).",
)
@click.option("--roi", help="Only this region: x,y,w,h or 'x1,y1 x2,y2 x3,y3' (px).")
@click.option(
    "--camera",
    type=CAMERA_CHOICE,
    default="affine",
    show_default=True,
    help="Global-motion model fitted to split camera from object motion.",
)
@click.option(
    "--noise-floor",
    type=float,
    help="Still below this displacement, px (default: chosen from the flow).",
)
@click.option(
    "--no-consistency",
    is_flag=True,
    help="Skip the forward–backward check (twice as fast, no occlusion mask).",
)
@click.option("--bins", type=int, default=16, show_default=True, help="Direction histogram bins.")
@click.option(
    "--save-flow",
    type=click.Path(dir_okay=False),
    help="Write the flow: .flo, .png (KITTI) or .npy.",
)
@click.option(
    "--save-vis",
    metavar="PREFIX",
    help="Write PREFIX_color.png, PREFIX_arrows.png and PREFIX_rose.png.",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def pair(
    frame0: str,
    frame1: str,
    dt: float | None,
    fps: float | None,
    method: str,
    reference: str,
    y_axis: str,
    roi: str | None,
    camera: str,
    noise_floor: float | None,
    no_consistency: bool,
    bins: int,
    save_flow: str | None,
    save_vis: str | None,
    as_json: bool,
) -> None:
    """Which way things moved between two images, and how fast.

    \b
    Example:  flowdir pair frame10.png frame11.png --fps 30 --json
    """

    from .field import Region
    from .pair import analyze_pair

    result = analyze_pair(
        frame0,
        frame1,
        method=method,
        dt=dt,
        fps=fps,
        reference=reference,
        region=Region.parse(roi) if roi else None,
        noise_floor=noise_floor,
        camera=None if camera == "none" else camera,
        consistency=not no_consistency,
        bins=bins,
    )
    flow, stats, hist = result.flow, result.stats, result.histogram
    out = result.to_dict(y_axis=y_axis)
    if save_flow:
        from . import io

        out["flow_file"] = str(io.write_flow(save_flow, flow))
    if save_vis:
        out["pictures"] = _save_pictures(save_vis, frame0, flow, stats, hist, reference)
    if as_json:
        click.echo(json.dumps(out))
        return
    _print_pair(out)


def _save_pictures(
    prefix: str, frame0: str, flow: Any, stats: Any, hist: Any, reference: str
) -> list[str]:
    from . import viz
    from .estimators._frames import read_frame

    first = read_frame("frame0", frame0)
    if first.ndim == 3:  # OpenCV reads BGR; the pictures are RGB
        first = first[..., 2::-1]
    paths = []
    for name, data in viz.pair_pictures(first, flow, stats, hist, reference).items():
        path = Path(f"{prefix}_{name}.png")
        try:
            path.write_bytes(data)
        except OSError as exc:
            raise FlowdirError(f"--save-vis: cannot write {path} ({exc.strerror})") from None
        paths.append(str(path))
    return paths


def _print_pair(r: dict[str, Any]) -> None:
    su = r["speed_unit"]
    d = r["dominant_direction_deg"]
    rows = [
        ("frames", f"{r['width']}×{r['height']} px, method {r['method']} ({r['ms']:.0f} ms)"),
        (
            "direction",
            "undefined (nothing moves)"
            if d is None
            else f"{d:.2f}°  ({r['reference']}), {r['description']}, {r['compass']}",
        ),
        (
            "speed",
            f"median {_fmt(r['speed'], 4)} {su} (p10 {_fmt(r['speed_p10'], 3)}, "
            f"p90 {_fmt(r['speed_p90'], 3)})",
        ),
        ("mean v", f"vx {_fmt(r['vx'], 4)}, vy {_fmt(r['vy'], 4)} {su} (y {r['y_axis']})"),
        ("coherence", f"{_fmt(r['coherence'], 3)} (1 = all pixels move one way)"),
        (
            "moving",
            f"{100 * r['moving_fraction']:.1f}% of trusted pixels "
            f"(still below {_fmt(r['noise_floor_px'], 3)} px); "
            f"{100 * r['valid_fraction']:.1f}% trusted",
        ),
    ]
    cam = r.get("camera")
    if cam:
        cd = "still" if cam["direction"] is None else f"{cam['direction']:.1f}°"
        rows.append(
            (
                "camera",
                f"scene moves {cd}, {_fmt(cam['speed'], 3)} {su} at the centre; "
                f"rotation {cam['rotation']:.2f}°, scale {cam['scale']:.4f}",
            )
        )
        obj = r.get("objects")
        if obj:
            od = obj["dominant_direction_deg"]
            rows.append(
                (
                    "objects",
                    "no motion against the scene"
                    if od is None
                    else f"{od:.1f}° at {_fmt(obj['speed'], 4)} {su} "
                    f"({100 * obj['moving_fraction']:.1f}% of pixels)",
                )
            )
    for key in ("flow_file", "pictures"):
        if r.get(key):
            rows.append(("wrote", ", ".join(r[key]) if isinstance(r[key], list) else r[key]))
    click.echo("\n".join(f"{k:<10} {v}" for k, v in rows))


def _analysis_options(f: Any) -> Any:
    """The options ``flowdir video`` and ``flowdir batch`` share, in one place."""
    f = click.option(
        "--calibrate",
        metavar="x1,y1,x2,y2,METRES",
        help="Two pixels a known distance apart (instead of --m-per-px).",
    )(f)
    f = click.option("--m-per-px", type=float, help="Metres per pixel: adds m/s and km/h.")(f)
    f = click.option(
        "--smooth",
        type=int,
        default=5,
        show_default=True,
        help="Pairs in the smoothed direction (circular moving mean).",
    )(f)
    f = click.option(
        "--compensate",
        is_flag=True,
        help="Judge --expect on motion relative to the scene (moving camera).",
    )(f)
    f = click.option("--camera", type=CAMERA_CHOICE, default="affine", show_default=True)(f)
    f = click.option(
        "--hysteresis",
        type=float,
        default=5.0,
        show_default=True,
        help="Degrees inside the tolerance needed to end an alert.",
    )(f)
    f = click.option(
        "--alert-after",
        type=float,
        default=0.5,
        show_default=True,
        help="Seconds a deviation (or a return) must last.",
    )(f)
    f = click.option(
        "--expect",
        "expects",
        multiple=True,
        metavar="[NAME:]DIR±TOL",
        help="Expected direction, e.g. 90±30 (degrees in --reference).",
    )(f)
    f = click.option("--grid", metavar="RxC", help="Rows per grid cell too, e.g. 2x3.")(f)
    f = click.option(
        "--roi",
        "rois",
        multiple=True,
        metavar="[NAME=]x,y,w,h",
        help="A region with its own rows (and alerts); repeatable.",
    )(f)
    f = click.option("--reference", type=REFERENCE_CHOICE, default="right-ccw", show_default=True)(
        f
    )
    f = click.option("--scale", "resize", type=float, help="Resize frames by this factor first.")(f)
    f = click.option(
        "--step", type=int, default=1, show_default=True, help="Pairs are this many frames apart."
    )(f)
    return f


# --- video -----------------------------------------------------------------------------


def _parse_m_per_px(m_per_px: float | None, calibrate: str | None) -> float | None:
    if m_per_px is not None and calibrate:
        raise FlowdirError("give --m-per-px or --calibrate, not both")
    if calibrate:
        try:
            x1, y1, x2, y2, metres = (float(v) for v in calibrate.split(","))
        except ValueError:
            raise FlowdirError(f"--calibrate {calibrate!r}: expected x1,y1,x2,y2,METRES") from None
        m_per_px = motion.metres_per_pixel((x1, y1), (x2, y2), metres)
    return m_per_px


def _parse_grid(grid: str | None) -> tuple[int, int] | None:
    if not grid:
        return None
    try:
        r, c = (int(v) for v in grid.lower().split("x"))
    except ValueError:
        raise FlowdirError(f"--grid {grid!r}: expected ROWSxCOLS, e.g. 2x3") from None
    return r, c


def _parse_rois(rois: tuple[str, ...]) -> list[Any]:
    from .field import Region

    regions = []
    for i, text in enumerate(rois):
        reg = Region.parse(text)
        regions.append(reg if reg.name else Region(f"roi{i + 1}", reg.rect, reg.polygon))
    return regions


def _parse_expect(texts: tuple[str, ...], after: float, hysteresis: float) -> Any:
    from .video import parse_expect

    return parse_expect(texts, min_duration=after, hysteresis=hysteresis)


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
    as_json: bool,
    quiet: bool,
) -> None:
    """Direction and speed over time for a video, an image sequence or a camera.

    \b
    Example:  flowdir video traffic.mp4 --expect 0±45 --out rows.csv --events alerts.csv
    """
    from .video import analyze_video, keep_freed_memory

    keep_freed_memory()
    m_per_px = _parse_m_per_px(m_per_px, calibrate)
    grid_rc = _parse_grid(grid)
    regions = _parse_rois(rois)
    progress, bar = _progress(quiet)
    try:
        result = analyze_video(
            source,
            out=out,
            events=events,
            annotate=annotate,
            plot=plot,
            m_per_px=m_per_px,
            keep_rows=False,
            progress=progress,
            method=method,
            reference=reference,
            regions=regions,
            grid=grid_rc,
            expect=_parse_expect(expects, alert_after, hysteresis),
            camera=None if camera == "none" else camera,
            compensate=compensate,
            smooth=smooth,
            fps=fps,
            start=start,
            end=end,
            step=step,
            scale=resize,
            max_frames=max_frames,
        )
    finally:
        if bar is not None:
            bar.stop()
    s = result.summary
    if as_json:
        click.echo(json.dumps(s))
    else:
        _print_video(s, out=out, events=events, annotate=annotate, plot=plot)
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
        ("alerts", str(s["alerts"])),
    ]
    if s.get("stopped"):
        rows.append(("stopped", f"{s['stopped']}: the results so far are kept"))
    rows += [("wrote", f) for f in files.values() if f]
    click.echo("\n".join(f"{k:<10} {v}" for k, v in rows))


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
    log_level: str,
    access_log: bool,
    loop: str,
    http: str,
) -> None:
    """The web app: the calculator page and the JSON API (docs at /docs).

    \b
    Example:  flowdir serve            # then open http://127.0.0.1:8000
    """
    import uvicorn

    from .video import keep_freed_memory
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
    # The ~70,000 objects of the imports live as long as the server: out of the cyclic
    # GC's reach, its full collections stop pausing every request in flight for ~20 ms.
    gc.collect()
    gc.freeze()
    keep_freed_memory()  # its video jobs run the same pipeline as `flowdir video`
    uvicorn.run(
        app, host=host, port=port, log_level=log_level, access_log=access_log, loop=loop, http=http
    )


# --- batch -----------------------------------------------------------------------------


@cli.command()
@click.argument("inputs", nargs=-1, required=True)
@click.option(
    "--out",
    required=True,
    type=click.Path(file_okay=False),
    help="Dataset folder (Parquet: rows/, events/, summary/). Re-run to resume.",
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
    as_json: bool,
    quiet: bool,
) -> None:
    """Many videos on Dask into a Parquet dataset; re-running resumes.

    INPUTS are video files, folders (searched recursively), globs, or manifest
    CSVs with per-video options (see docs/batch.md). Exit code 1 when some videos
    failed (their summary rows say why), 2 for a bad command line.

    \b
    Example:  flowdir batch clips/ --out dataset --expect 0±45 --chunk-seconds 60
    """
    from . import batch as batch_mod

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
            out=out,
            scheduler=scheduler,
            workers=workers,
            chunk_seconds=chunk_seconds,
            method=method,
            reference=reference,
            regions=_parse_rois(rois),
            grid=_parse_grid(grid),
            expect=_parse_expect(expects, alert_after, hysteresis),
            alert_after=alert_after,
            hysteresis=hysteresis,
            camera=None if camera == "none" else camera,
            compensate=compensate,
            smooth=smooth,
            step=step,
            scale=resize,
            fps=fps,
            m_per_px=_parse_m_per_px(m_per_px, calibrate),
            progress=progress,
            on_dashboard=dashboard,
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
            what += f", {s['alerts']} alert{'s' * (s['alerts'] != 1)}"
        else:
            what = s["error"] or ""
        rows.append((s["video"], s["status"], str(s["pairs"]), what))
    width = max(len(r[0]) for r in rows)
    for vid, status, pairs, what in rows:
        click.echo(f"{vid:<{width}}  {status:<5}  {pairs:>6} pairs  {what}")
    n = len(result.summaries)
    click.echo(
        f"{n} video{'s' * (n != 1)}: {len(result.computed)} analysed now, "
        f"{len(result.skipped)} already done, {len(result.failed)} failed; "
        f"{result.pairs} pairs in {result.seconds:.1f} s → {result.out} (rows/, events/, summary/)"
    )


# --- entry point -------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    """Run the CLI. Bad input: one line on stderr and exit code 2."""
    try:
        rv = cli.main(args=argv, prog_name="flowdir", standalone_mode=False)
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
    return rv if isinstance(rv, int) else 0  # click returns Exit codes when not standalone


if __name__ == "__main__":
    sys.exit(main())
