"""What the ``flowdir`` commands share: the click group, option types and option sets, number
formatting, the parsers of the options ``video`` and ``batch`` share, and ``main`` (error
handling and exit codes).

Each command lives in its own module of this package and registers itself on ``cli``.
"""

from __future__ import annotations

import math
from typing import Any

import click

from .. import motion
from ..motion import FlowdirError

REFERENCE_CHOICE = click.Choice(list(motion.REFERENCES))
Y_AXIS_CHOICE = click.Choice(list(motion.Y_AXES))
RANGE_CHOICE = click.Choice(list(motion.ANGLE_RANGES))
CAMERA_CHOICE = click.Choice(["affine", "homography", "none"])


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


# --- option sets ---------------------------------------------------------------------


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


# --- parsers of the options video and batch share --------------------------------------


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
    from ..field import Region

    regions = []
    for i, text in enumerate(rois):
        reg = Region.parse(text)
        regions.append(reg if reg.name else Region(f"roi{i + 1}", reg.rect, reg.polygon))
    return regions


def _parse_expect(texts: tuple[str, ...], after: float, hysteresis: float) -> Any:
    from ..video import parse_expect

    return parse_expect(texts, min_duration=after, hysteresis=hysteresis)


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
