"""A video job's options (a JSON object) → keyword arguments of :func:`flowdir.analyze_video`.

The names and meanings follow ``flowdir video``'s options (``--roi`` → ``roi``,
``--expect`` → ``expect``, ``--camera none`` → ``"camera": "none"`` …); see
docs/web.md. Everything is checked before a job is queued, so that a bad option is
a 422 naming it (``options.method``), not a job that fails later.
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .. import motion
from ..motion import FlowdirError

__all__ = [
    "OptionError",
    "Plan",
    "VideoOptions",
    "check_method",
    "check_video_options",
    "parse_expect",
    "parse_regions",
    "video_kwargs",
]

ReferenceName = Literal[tuple(motion.REFERENCES)]  # type: ignore[valid-type]


class OptionError(FlowdirError):
    """A bad option; ``field`` names it as the API reports it (``options.roi``, ``method``)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


class VideoOptions(BaseModel):
    """What ``POST /api/v1/jobs`` takes in its ``options`` field (all optional)."""

    model_config = ConfigDict(extra="forbid")

    method: str = Field("fast", description="Preset or method, as `flowdir methods` lists them.")
    params: dict[str, Any] = Field(default_factory=dict, description="The method's parameters.")
    reference: ReferenceName = Field("right-ccw", description="Reference of every direction.")  # type: ignore[valid-type]
    roi: str | list[str] | None = Field(
        None,
        description="Region(s) with rows of their own: '[NAME=]x,y,w,h' or 'x1,y1 x2,y2 x3,y3', "
        "in pixels of the analysed frames (after `scale`).",
    )
    grid: str | None = Field(None, description="Rows per grid cell too, 'ROWSxCOLS'.")
    expect: str | dict[str, str] | None = Field(
        None, description="Expected direction '90±30' (degrees), or {scope: '90±30'}."
    )
    alert_after: float = Field(0.5, ge=0, description="Seconds a deviation must last.")
    hysteresis: float = Field(5.0, ge=0, description="Degrees inside tolerance to end one.")
    camera: Literal["affine", "homography", "none"] = "affine"
    compensate: bool = Field(False, description="Judge `expect` with camera motion removed.")
    noise_floor: float | None = Field(None, ge=0, description="Still below this, px.")
    smooth: int = Field(5, ge=1, description="Pairs in the smoothed direction.")
    step: int = Field(1, ge=1, description="Pairs are this many frames apart.")
    scale: float | None = Field(None, gt=0, le=4, description="Resize frames first.")
    start: float | None = Field(None, ge=0, description="Start at this time, s.")
    end: float | None = Field(None, ge=0, description="Stop at this time, s.")
    max_frames: int | None = Field(None, ge=2, description="Stop after this many frames.")
    m_per_px: float | None = Field(None, gt=0, description="Metres per pixel: adds m/s, km/h.")
    annotate: bool = Field(False, description="Also write an annotated video.")


def _first_error(exc: ValidationError, prefix: str) -> OptionError:
    err = exc.errors()[0]
    loc = [str(p) for p in err.get("loc", ())]
    name = loc[0] if loc else ""
    field = f"{prefix}{name}" if name else prefix.rstrip(".")
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        known = ", ".join(VideoOptions.model_fields)
        return OptionError(field, f"{field} is not an option; the options are: {known}")
    msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
    got = err.get("input")
    tail = f"; got {got!r}" if got is not None and len(repr(got)) < 60 else ""
    return OptionError(field, f"{field}: {msg}{tail}")


def check_method(name: str, params: dict[str, Any] | None = None, field: str = "method") -> None:
    """Raise OptionError unless ``name`` is a registered method taking ``params``."""
    from ..estimators import get_method

    try:
        m = get_method(name)
    except FlowdirError as exc:
        raise OptionError(field, str(exc)) from None
    try:
        m.bind(params or {})
    except FlowdirError as exc:
        raise OptionError(field.replace("method", "params"), str(exc)) from None


def parse_regions(
    roi: str | list[str] | None, field: str = "roi", *, name: bool = True
) -> list[Any]:
    """Regions from ``'[NAME=]x,y,w,h'`` texts; with ``name``, unnamed ones become roi1, …"""
    from ..field import Region

    texts = [roi] if isinstance(roi, str) else list(roi or [])
    out = []
    for i, text in enumerate(texts):
        try:
            reg = Region.parse(text)
        except FlowdirError as exc:
            raise OptionError(field, str(exc)) from None
        out.append(reg if reg.name or not name else Region(f"roi{i + 1}", reg.rect, reg.polygon))
    return out


def parse_expect(
    expect: str | dict[str, str] | None,
    *,
    alert_after: float = 0.5,
    hysteresis: float = 5.0,
    field: str = "expect",
) -> Any:
    """An Expectation (or one per scope) from ``'90±30'`` or ``{scope: '90±30'}``."""
    from ..video import Expectation

    if expect is None or expect == "":
        return None
    try:
        if isinstance(expect, str):
            return Expectation.parse(expect, min_duration=alert_after, hysteresis=hysteresis)
        return {
            scope: Expectation.parse(text, min_duration=alert_after, hysteresis=hysteresis)
            for scope, text in expect.items()
        }
    except FlowdirError as exc:
        raise OptionError(field, str(exc)) from None


def _grid(text: str | None) -> tuple[int, int] | None:
    if not text:
        return None
    try:
        r, c = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise OptionError("options.grid", f"grid {text!r}: expected ROWSxCOLS, e.g. 2x3") from None
    return r, c


def _parse(options: dict[str, Any]) -> VideoOptions:
    try:
        o = VideoOptions(**options)
    except ValidationError as exc:
        raise _first_error(exc, "options.") from None
    check_method(o.method, o.params, field="options.method")
    return o


class Plan(NamedTuple):
    """A video job's options, parsed: analyze_video's keywords, the method's, annotate?"""

    kwargs: dict[str, Any]
    params: dict[str, Any]
    annotate: bool


def video_kwargs(options: dict[str, Any]) -> Plan:
    """Keyword arguments for :func:`flowdir.analyze_video` (less the method's parameters)."""
    o = _parse(options)
    kwargs = {
        "method": o.method,
        "reference": o.reference,
        "regions": parse_regions(o.roi, field="options.roi"),
        "grid": _grid(o.grid),
        "expect": parse_expect(
            o.expect, alert_after=o.alert_after, hysteresis=o.hysteresis, field="options.expect"
        ),
        "camera": None if o.camera == "none" else o.camera,
        "compensate": o.compensate,
        "noise_floor": o.noise_floor,
        "smooth": o.smooth,
        "step": o.step,
        "scale": o.scale,
        "start": o.start,
        "end": o.end,
        "max_frames": o.max_frames,
        "m_per_px": o.m_per_px,
    }
    return Plan(kwargs, dict(o.params), o.annotate)


def check_video_options(options: dict[str, Any]) -> dict[str, Any]:
    """The options as they will be stored with the job, after every check."""
    video_kwargs(options)
    return _parse(options).model_dump(exclude_unset=True)
