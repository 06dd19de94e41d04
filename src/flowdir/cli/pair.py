"""``flowdir pair``: which way things moved between two images, its pictures and its report."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import click

from ..motion import FlowdirError
from .common import CAMERA_CHOICE, REFERENCE_CHOICE, Y_AXIS_CHOICE, _fmt, cli


def _time_options(f: Any) -> Any:
    f = click.option("--fps", type=float, help="Frame rate, frames/s (instead of --dt).")(f)
    f = click.option("--dt", type=float, help="Seconds between the two frames.")(f)
    return f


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
    help="Write the dense flow (every pixel): .flo, .png (KITTI) or .npy. The "
    "forward–backward trust mask is not in it: see --save-mask and --mark-unknown.",
)
@click.option(
    "--save-mask",
    type=click.Path(dir_okay=False),
    metavar="FILE.png",
    help="Write the trust mask as an 8-bit PNG: 255 where the forward–backward check "
    "passed, 0 where it failed (all 255 with --no-consistency).",
)
@click.option(
    "--mark-unknown",
    is_flag=True,
    help="In --save-flow, write pixels that fail the forward–backward check as unknown "
    "(1e10 in .flo, invalid in KITTI PNG, NaN in .npy), as before.",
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
    save_mask: str | None,
    mark_unknown: bool,
    save_vis: str | None,
    as_json: bool,
) -> None:
    """Which way things moved between two images, and how fast.

    \b
    Example:  flowdir pair frame10.png frame11.png --fps 30 --json
    """

    from ..field import Region
    from ..pair import analyze_pair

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
        from .. import io

        out["flow_file"] = str(io.write_flow(save_flow, flow, unknown=mark_unknown))
    if save_mask:
        from .. import io

        out["mask_file"] = str(io.write_mask(save_mask, flow))
    if save_vis:
        out["pictures"] = _save_pictures(save_vis, frame0, flow, stats, hist, reference)
    if as_json:
        click.echo(json.dumps(out))
        return
    _print_pair(out)


def _save_pictures(
    prefix: str, frame0: str, flow: Any, stats: Any, hist: Any, reference: str
) -> list[str]:
    from .. import viz
    from ..estimators._frames import read_frame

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
        cd = "still" if cam["direction"] is None else f"the scene moves {cam['direction']:.1f}°"
        rows.append(
            (
                "camera",
                f"{cd}, {_fmt(cam['speed'], 3)} {su} at the centre; "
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
    for key in ("flow_file", "mask_file", "pictures"):
        if r.get(key):
            rows.append(("wrote", ", ".join(r[key]) if isinstance(r[key], list) else r[key]))
    click.echo("\n".join(f"{k:<10} {v}" for k, v in rows))
