"""What the ``flowdir`` commands share: the click group, option types and option sets, number
formatting, the options ``video`` and ``batch`` share (read into one ``AnalysisOptions``),
and ``main`` (error handling and exit codes).

Each command lives in its own module of this package and registers itself on ``cli``.
"""

from __future__ import annotations

import math
import re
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


def _object_options(f: Any = None, *, outputs: tuple[Any, ...] = ()) -> Any:
    """The objects, counting-line and still-gate options of ``video`` and ``batch``.

    ``outputs``: more option decorators (``video``'s object and counts files), listed
    after ``--no-objects`` and before ``--count-bin``. Without them it is a plain
    decorator, ``@_object_options``; with them, ``@_object_options(outputs=(...))``.
    """
    if f is None:
        return lambda g: _object_options(g, outputs=outputs)
    f = click.option(
        "--count-bin", type=float, default=60.0, show_default=True, help="Seconds per counts bin."
    )(f)
    for option in reversed(outputs):
        f = option(f)
    f = click.option(
        "--no-objects", is_flag=True, help="No objects or tracks (lines then measure flux only)."
    )(f)
    f = click.option(
        "--line",
        "lines",
        multiple=True,
        metavar="NAME=x1,y1,x2,y2",
        help="A counting line (source pixels, y down): tracks crossing it each way; repeatable.",
    )(f)
    f = click.option(
        "--min-speed",
        type=float,
        default=0.0,
        show_default=True,
        help="Objects slower than this (px/s of the source) are dropped.",
    )(f)
    f = click.option(
        "--min-area",
        type=float,
        default=100.0,
        show_default=True,
        help="Least moving area, px² of the source: for a pair to move (else still) and an object.",
    )(f)
    f = click.option(
        "--noise-floor",
        type=float,
        help="Still below this displacement, px per pair (source pixels); default from the flow.",
    )(f)
    return f


# --- the options video and batch share, as one AnalysisOptions -----------------------


#: The click parameters of ``video`` and ``batch`` that are analysis options.
_OPTION_PARAMS = (
    "method", "fps", "start", "end", "max_frames", "step", "reference", "grid", "alert_after",
    "hysteresis", "camera", "compensate", "smooth", "m_per_px", "calibrate",
    "noise_floor", "min_area", "min_speed", "count_bin",
)  # fmt: skip


def _video_options(params: dict[str, Any]) -> Any:
    """The :class:`~flowdir.video.AnalysisOptions` of a command's click ``params``
    (:func:`_analysis_options`, ``--method``, ``--fps`` …); a bad option is a
    :class:`FlowdirError` naming its flag (``--roi``, ``--alert-after``)."""
    from ..video.options import AnalysisOptions, OptionError

    values = {k: params[k] for k in _OPTION_PARAMS if k in params}
    values.update(
        roi=list(params["rois"]), expect=list(params["expects"]) or None, scale=params["resize"]
    )
    if "lines" in params:  # --line NAME=x1,y1,x2,y2, repeatable
        values["line"] = list(params["lines"])
    if "no_objects" in params:
        values["objects"] = not params["no_objects"]
    try:
        return AnalysisOptions.parse(values)
    except OptionError as exc:
        raise FlowdirError(_flag_message(exc.field, str(exc))) from None


def _flag_message(field: str, message: str) -> str:
    """``message`` with option names as flags: ``alert_after`` → ``--alert-after``."""
    top = field.split(".")[0]
    names = {top, "m_per_px", "alert_after", "max_frames"} | ({"start"} if top == "end" else set())
    pattern = r"(?<![\w.-])(" + "|".join(map(re.escape, sorted(names))) + r")\b"
    text = re.sub(pattern, lambda m: "--" + m.group(1).replace("_", "-"), message)
    flag = "--" + top.replace("_", "-")
    return text if flag in text else f"{flag}: {text}"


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
