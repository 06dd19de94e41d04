"""One validated set of options for a video analysis, shared by every interface.

:class:`AnalysisOptions` says what to read, how to analyse it and what to report;
:func:`~flowdir.video.track` and :func:`~flowdir.video.analyze_video` take it whole.
Every field is checked when the object is made, so a bad option is an
:class:`OptionError` naming it (``roi``, ``expect``, ``params.alpha`` …) before a
frame is decoded. :meth:`AnalysisOptions.parse` reads the text forms that CLI flags,
web JSON options and batch manifest cells share; :meth:`AnalysisOptions.to_dict`
writes them back (JSON-ready), so that ``parse(o.to_dict()) == o``.

Units: seconds for times, degrees (in ``reference``) for directions, and pixels of
the *source* (the decoded frame before ``scale``) for every position, size and speed:
regions, lines, ``noise_floor``, ``min_area`` (px²), ``min_speed`` (px/s), whatever
``scale`` the frames are processed at (the pipeline converts).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

from .. import motion
from ..field import Region
from ..motion import FlowdirError
from ..objects.lines import CountingLine
from .temporal import MIN_AREA, MIN_SPEED, Expectation, parse_expect

__all__ = ["AnalysisOptions", "OptionError"]

#: The most grid rows (and columns) a grid may have.
MAX_GRID = 64

CAMERAS = ("affine", "homography")


class OptionError(FlowdirError):
    """A bad option; ``field`` names it as users write it (``roi``, ``params.alpha``)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


# --- checks of one value ---------------------------------------------------------------


def _got(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _number(name: str, v: Any, *, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, numbers.Real):
        raise OptionError(name, f"{name} must be a number ({what}); got {_got(v)}")
    try:
        f = float(v)
    except OverflowError:
        f = math.inf
    if not math.isfinite(f):
        raise OptionError(name, f"{name} must be a finite number ({what}); got {_got(v)}")
    return f


def _whole(name: str, v: Any, *, low: int, high: int | None = None, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise OptionError(name, f"{name} must be a whole number ({what}); got {_got(v)}")
    i = int(v)
    if i < low or (high is not None and i > high):
        bound = f"≥ {low}" if high is None else f"from {low} to {high}"
        raise OptionError(name, f"{name} must be {bound} ({what}); got {i}")
    return i


def _plain(x: float) -> str:
    """``x`` as digits without an exponent, parsing back to the same float."""
    text = format(Decimal(repr(float(x))), "f")
    return text[:-2] if text.endswith(".0") else text


def _region_text(r: Region) -> str:
    if r.rect is not None:
        coords = ",".join(str(v) for v in r.rect)
    else:
        coords = " ".join(f"{_plain(x)},{_plain(y)}" for x, y in r.polygon or ())
    return f"{r.name}={coords}" if r.name else coords


def _expect_text(e: Expectation) -> str:
    return f"{_plain(e.center)}±{_plain(e.tolerance)}"


# --- the options -----------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class AnalysisOptions:
    """How to analyse a video: what to read, how to analyse, what to report.

    What to read
    ------------
    fps : float > 0, optional
        Frame rate of an image sequence (frames/s); video files carry timestamps.
    start, end : float ≥ 0, optional
        Seconds: pairs from ``start`` on whose first frame is before ``end``;
        ``end`` > ``start``.
    step : int ≥ 1
        Pairs are ``step`` frames apart.
    scale : float, 0 < scale ≤ 4, optional
        Resize frames by this factor on decoding (to save time). Every position,
        size and speed stays in the source's pixels (regions, lines, boxes,
        ``noise_floor``, ``min_area``, ``min_speed``, ``m_per_px``, the rows' speeds).
    max_frames : int ≥ 2, optional
        Stop after this many kept frames.

    How to analyse
    --------------
    method : str
        A registered method or preset (``flowdir methods``); default ``"fast"``.
    params : {name: value}
        The method's parameters (only those it takes; checked and normalised).
    reference : str
        Reference of every direction (see :mod:`flowdir.motion`).
    camera : "affine", "homography" or None
        Fit the camera motion and report object motion apart from it (None: off).
    compensate : bool
        Judge ``expect`` on the object motion (camera motion removed).
    noise_floor : float ≥ 0, optional
        Still below this displacement, px per pair (source pixels); default chosen
        per pair from the flow.
    smooth : int ≥ 1
        Pairs in the causal circular moving mean of the direction (1 = off).
    stats_step : int ≥ 1, optional
        Statistics on every ``stats_step``-th pixel (default: about 25 000 samples).
    workers : int ≥ 1, optional
        Pairs computed at once (default: one per core).
    regions : tuple of Region
        Regions with statistics (and alerts) of their own, in source pixels (they
        must lie in the frame). An unnamed region is named by its label (``"rect 0,0,8,8"``), the
        scope name its rows had before; names are distinct, without ``=``, and
        ``"frame"`` is reserved for the whole frame.
    grid : (rows, cols), each 1 to 64, optional
        Statistics per grid cell too (scopes ``r0c0`` …).
    objects : bool
        Group moving pixels into objects and track them (default True): object rows,
        line counts, per-object alerts and the summary's tracks need them.
    min_area : float ≥ 0 (px², source pixels)
        Least moving area: for a pair to count as moving (else it is *still*: no
        direction, speed 0) and for an object. Default 100 (a 10 × 10 px patch).
    min_speed : float ≥ 0 (px/s, source pixels)
        Objects slower than this are dropped, and a scope's alert needs at least
        this speed. Default 0: the frames' evidence of motion decides alone.

    What to report
    --------------
    expect : Expectation, {scope: Expectation} or None
        The expected direction, for every scope or per scope (``"frame"``, a region
        or a grid cell). Text is read as :func:`parse_expect` reads it (``"90±30"``
        is one expectation for every scope, ``"left:90±30"`` one for ``left``).
    alert_after : float ≥ 0 (s)
        How long a deviation, or a return, must last. Default: the given
        expectations' ``min_duration`` (they must agree), else 0.5 s. Given, it
        applies to every expectation.
    hysteresis : float ≥ 0 (°), below every tolerance
        Degrees inside the tolerance needed to end an alert; default as for
        ``alert_after``, else 5°.
    m_per_px : float > 0, optional
        Metres per pixel (source pixels): adds m/s and km/h to rows and summary.
    lines : tuple of CountingLine
        Directional counting lines (source pixels, y down; each end in the frame):
        tracks crossing each, per heading (the segment's two normals). Needs
        ``objects`` for counts; the flux (moving area across, px²/s) needs none.
    count_bin : float > 0 (s)
        Width of the time bins of the line counts export; default 60 s.

    Raises
    ------
    OptionError
        The first bad field, with ``.field`` naming it as users write it.
    """

    # what to read
    fps: float | None = None
    start: float | None = None
    end: float | None = None
    step: int = 1
    scale: float | None = None
    max_frames: int | None = None
    # how to analyse
    method: str = "fast"
    params: dict[str, Any] = field(default_factory=dict)
    reference: str = "right-ccw"
    camera: str | None = "affine"
    compensate: bool = False
    noise_floor: float | None = None
    smooth: int = 5
    stats_step: int | None = None
    workers: int | None = None
    regions: tuple[Region, ...] = ()
    grid: tuple[int, int] | None = None
    objects: bool = True
    min_area: float = MIN_AREA
    min_speed: float = MIN_SPEED
    # what to report
    expect: Expectation | dict[str, Expectation] | None = None
    alert_after: float | None = None
    hysteresis: float | None = None
    m_per_px: float | None = None
    lines: tuple[CountingLine, ...] = ()
    count_bin: float = 60.0

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        # what to read
        if self.fps is not None:
            fps = _number("fps", self.fps, what="frames per second")
            if fps <= 0:
                raise OptionError("fps", f"fps must be > 0 frames per second; got {self.fps!r}")
            put("fps", fps)
        for name in ("start", "end"):
            v = getattr(self, name)
            if v is not None:
                v = _number(name, v, what="seconds")
                if v < 0:
                    raise OptionError(name, f"{name} must be ≥ 0 seconds; got {v!r}")
                put(name, v)
        if self.start is not None and self.end is not None and self.end <= self.start:
            raise OptionError("end", f"end ({self.end} s) must be after start ({self.start} s)")
        put("step", _whole("step", self.step, low=1, what="frames between a pair's two"))
        if self.scale is not None:
            scale = _number("scale", self.scale, what="a resize factor")
            if not 0 < scale <= 4:
                raise OptionError("scale", f"scale must be > 0 and ≤ 4; got {self.scale!r}")
            put("scale", scale)
        if self.max_frames is not None:
            put("max_frames", _whole("max_frames", self.max_frames, low=2, what="a pair"))

        # how to analyse
        self._check_method()
        if self.reference not in motion.REFERENCES:
            raise OptionError(
                "reference",
                f"reference {self.reference!r} is not known; "
                f"choose one of: {', '.join(motion.REFERENCES)}",
            )
        if self.camera is not None and self.camera not in CAMERAS:
            raise OptionError(
                "camera",
                f"camera must be one of: {', '.join(CAMERAS)}, none; got {_got(self.camera)}",
            )
        if not isinstance(self.compensate, bool):
            raise OptionError(
                "compensate", f"compensate must be true or false; got {_got(self.compensate)}"
            )
        if self.noise_floor is not None:
            nf = _number("noise_floor", self.noise_floor, what="px")
            if nf < 0:
                raise OptionError("noise_floor", f"noise_floor must be ≥ 0 px; got {nf!r}")
            put("noise_floor", nf)
        put("smooth", _whole("smooth", self.smooth, low=1, what="pairs; 1 = off"))
        if self.stats_step is not None:
            put("stats_step", _whole("stats_step", self.stats_step, low=1, what="pixels"))
        if self.workers is not None:
            put("workers", _whole("workers", self.workers, low=1, what="pairs at once"))
        scopes = self._check_regions()
        if not isinstance(self.objects, bool):
            raise OptionError("objects", f"objects must be true or false; got {_got(self.objects)}")
        for name, what in (("min_area", "px² of the source"), ("min_speed", "px/s of the source")):
            v = _number(name, getattr(self, name), what=what)
            if v < 0:
                raise OptionError(name, f"{name} must be ≥ 0 {what}; got {v!r}")
            put(name, v)

        # what to report
        self._check_expect(scopes)
        if self.m_per_px is not None:
            m = _number("m_per_px", self.m_per_px, what="metres per pixel")
            if m <= 0:
                raise OptionError("m_per_px", f"m_per_px must be > 0 metres per pixel; got {m!r}")
            put("m_per_px", m)
        self._check_lines()
        cb = _number("count_bin", self.count_bin, what="seconds")
        if cb <= 0:
            raise OptionError("count_bin", f"count_bin must be > 0 seconds; got {cb!r}")
        put("count_bin", cb)

    def _check_lines(self) -> None:
        lines = self.lines
        if isinstance(lines, CountingLine) or not isinstance(lines, list | tuple):
            raise OptionError(
                "line", f"lines must be a sequence of CountingLine; got {_got(lines)}"
            )
        for ln in lines:
            if not isinstance(ln, CountingLine):
                raise OptionError("line", f"lines must be CountingLine objects; got {_got(ln)}")
            if "=" in ln.name or not ln.name.strip():
                raise OptionError(
                    "line", f"line names must be non-empty, without '='; got {ln.name!r}"
                )
        names = [ln.name for ln in lines]
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise OptionError("line", f"lines need distinct names; twice: {', '.join(twice)}")
        object.__setattr__(self, "lines", tuple(lines))

    def _check_method(self) -> None:
        from ..estimators import get_method

        if not isinstance(self.method, str):
            raise OptionError("method", f"method must be a name; got {_got(self.method)}")
        try:
            m = get_method(self.method)
        except FlowdirError as exc:
            raise OptionError("method", str(exc)) from None
        if not isinstance(self.params, Mapping):
            raise OptionError("params", f"params must be a mapping; got {_got(self.params)}")
        params = {}
        for k, v in self.params.items():
            if not isinstance(k, str):
                raise OptionError("params", f"params: names must be text; got {_got(k)}")
            try:
                params[k] = m.bind({k: v})[k]
            except FlowdirError as exc:
                raise OptionError(f"params.{k}", str(exc)) from None
        object.__setattr__(self, "params", params)

    def _check_regions(self) -> list[str]:
        regs = self.regions
        if isinstance(regs, Region) or not isinstance(regs, list | tuple):
            raise OptionError("roi", f"regions must be a sequence of Region; got {_got(regs)}")
        named = []
        for r in regs:
            if not isinstance(r, Region):
                raise OptionError("roi", f"regions must be Region objects; got {_got(r)}")
            named.append(r if r.name else Region(r.label, r.rect, r.polygon))
        object.__setattr__(self, "regions", tuple(named))
        names = [r.name for r in named]
        if self.grid is not None:
            g = self.grid
            if not isinstance(g, list | tuple) or len(g) != 2:
                raise OptionError("grid", f"grid must be (rows, cols); got {_got(g)}")
            rows, cols = (
                _whole("grid", v, low=1, high=MAX_GRID, what="rows and columns") for v in g
            )
            object.__setattr__(self, "grid", (rows, cols))
            names += [f"r{r}c{c}" for r in range(rows) for c in range(cols)]
        bad = [n for n in names if "=" in n]
        if bad:
            raise OptionError("roi", f"region names cannot hold '='; got {bad[0]!r}")
        if "frame" in names:
            raise OptionError("roi", "'frame' is reserved for the whole frame: name it otherwise")
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise OptionError(
                "roi",
                f"regions need distinct names (grid cells are r0c0 …); twice: {', '.join(twice)}",
            )
        return ["frame", *names]

    def _check_expect(self, scopes: list[str]) -> None:
        given: dict[str, float] = {}
        for name in ("alert_after", "hysteresis"):
            v = getattr(self, name)
            if v is not None:
                what = "seconds" if name == "alert_after" else "degrees"
                v = _number(name, v, what=what)
                if v < 0:
                    raise OptionError(name, f"{name} must be ≥ 0 {what}; got {v!r}")
                given[name] = v
        # text is parsed without timing (0 s, 0°); the timing is applied below
        e = self.expect
        objects: list[Expectation] = []  # given as Expectation: their timing may count
        try:
            if isinstance(e, str | list | tuple):
                texts = [e] if isinstance(e, str) else list(e)
                if not all(isinstance(t, str) for t in texts):
                    raise OptionError("expect", f"expect: give texts like 90±30; got {_got(e)}")
                e = parse_expect(texts, min_duration=0.0, hysteresis=0.0)
            elif isinstance(e, Expectation):
                objects.append(e)
            elif isinstance(e, Mapping):
                objects += [x for x in e.values() if isinstance(x, Expectation)]
                e = {
                    s: Expectation.parse(x, min_duration=0.0, hysteresis=0.0)
                    if isinstance(x, str)
                    else x
                    for s, x in e.items()
                }
            elif e is not None:
                raise OptionError(
                    "expect",
                    f"expect must be an Expectation, {{scope: Expectation}} or text like "
                    f"90±30; got {_got(e)}",
                )
        except OptionError:
            raise
        except FlowdirError as exc:
            raise OptionError("expect", str(exc)) from None
        exps = [e] if isinstance(e, Expectation) else list((e or {}).values())
        notices = []
        for i, x in enumerate(exps):
            if not isinstance(x, Expectation):
                raise OptionError("expect", f"expect: not an Expectation: {_got(x)}")
            if not math.isfinite(x.center):
                raise OptionError("expect", f"expect: the direction must be finite; got {x.center}")
            if not -180 < x.center <= 180:
                # directions are reported in (−180°, 180°]: 400 → 40, 270 → −90, said
                centre = float(motion.angle_difference(x.center, 0))
                notices.append(
                    f"expect {_plain(x.center)}±{_plain(x.tolerance)} is read as "
                    f"{_plain(centre)}±{_plain(x.tolerance)} (directions run from -180° to 180°)"
                )
                exps[i] = dataclasses.replace(x, center=centre)
        object.__setattr__(self, "notices", tuple(notices))
        if isinstance(e, dict):
            e = dict(zip(e, exps, strict=True))
            unknown = [s for s in e if s not in scopes]
            if unknown:
                raise OptionError(
                    "expect",
                    f"expect names unknown scope(s): {', '.join(map(str, unknown))}; "
                    f"known: {', '.join(scopes)}",
                )
        # alert_after and hysteresis: as given, else as Expectation objects say, else defaults
        timing = {"alert_after": 0.5, "hysteresis": 5.0, **given}
        for name, attr in (("alert_after", "min_duration"), ("hysteresis", "hysteresis")):
            if name not in given:
                seen = {float(getattr(x, attr)) for x in objects}
                if len(seen) > 1:
                    raise OptionError(
                        name,
                        f"the expectations have different {attr}s ({sorted(seen)}); "
                        f"give one {name} for all",
                    )
                timing[name] = seen.pop() if seen else timing[name]
        try:
            fixed = [
                dataclasses.replace(
                    x, min_duration=timing["alert_after"], hysteresis=timing["hysteresis"]
                )
                for x in exps
            ]
        except FlowdirError as exc:
            raise OptionError(
                "hysteresis" if "hysteresis" in given else "expect", str(exc)
            ) from None
        if isinstance(e, Expectation):
            e = fixed[0]
        elif isinstance(e, dict):
            e = dict(zip(e, fixed, strict=True)) or None
        object.__setattr__(self, "expect", e)
        object.__setattr__(self, "alert_after", timing["alert_after"])
        object.__setattr__(self, "hysteresis", timing["hysteresis"])

    # --- text forms ----------------------------------------------------------------------

    #: The keys :meth:`parse` takes: the fields, ``roi`` (text) for ``regions``,
    #: ``line`` (text) for ``lines``, and ``calibrate``.
    KEYS = (
        "fps", "start", "end", "step", "scale", "max_frames",
        "method", "params", "reference", "camera", "compensate", "noise_floor", "smooth",
        "stats_step", "workers", "roi", "grid", "objects", "min_area", "min_speed",
        "expect", "alert_after", "hysteresis", "m_per_px", "calibrate", "line", "count_bin",
    )  # fmt: skip

    @classmethod
    def parse(cls, mapping: Mapping[str, Any]) -> AnalysisOptions:
        """Options from the text forms CLI flags, web JSON and manifest cells share.

        * numbers may be given as text (``"0.5"``, ``"2"``); None or ``""`` = not given;
        * ``roi``: ``"[NAME=]x,y,w,h"`` or a polygon ``"x1,y1 x2,y2 x3,y3"``, or a list
          of them; unnamed ones become ``roi1``, ``roi2`` … (by position);
        * ``grid``: ``"RxC"`` (or ``[rows, cols]``);
        * ``expect``: ``"90±30"`` (or ``90+-30``), a list of ``"NAME:90±30"``, or
          ``{scope: "90±30"}``; they get ``alert_after`` and ``hysteresis``;
        * ``camera``: ``"none"`` is None;
        * ``calibrate``: ``"x1,y1,x2,y2,METRES"`` (two pixels that far apart) gives
          ``m_per_px``; not with ``m_per_px``;
        * ``compensate``, ``objects``: true/false, also as text (``"true"``, ``"0"`` …);
        * ``line``: ``"NAME=x1,y1,x2,y2"`` (source pixels, y down) or a list of them;
          unnamed ones become ``line1``, ``line2`` … (by position).

        Examples
        --------
        >>> o = AnalysisOptions.parse({"roi": "0,0,8,8", "expect": "90±30", "step": "2"})
        >>> o.regions[0].name, o.expect.center, o.step
        ('roi1', 90.0, 2)
        """
        if not isinstance(mapping, Mapping):
            raise OptionError("options", f"options must be a mapping; got {_got(mapping)}")
        unknown = [k for k in mapping if k not in cls.KEYS]
        if unknown:
            raise OptionError(
                str(unknown[0]),
                f"{unknown[0]} is not an option; the options are: {', '.join(cls.KEYS)}",
            )
        raw = {k: v for k, v in mapping.items() if v is not None and v != ""}
        kw: dict[str, Any] = {}
        for k in (
            "fps", "start", "end", "scale", "noise_floor", "alert_after", "hysteresis",
            "min_area", "min_speed", "count_bin",
        ):  # fmt: skip
            if k in raw:
                kw[k] = _text_number(k, raw[k])
        if "m_per_px" in raw:
            kw["m_per_px"] = _text_number("m_per_px", raw["m_per_px"])
        for k in ("step", "max_frames", "smooth", "stats_step", "workers"):
            if k in raw:
                kw[k] = _text_whole(k, raw[k])
        for k in ("method", "reference"):
            if k in raw:
                kw[k] = raw[k]
        if "params" in raw:
            kw["params"] = raw["params"]
        if "camera" in raw:
            kw["camera"] = None if raw["camera"] == "none" else raw["camera"]
        for k in ("compensate", "objects"):
            if k in raw:
                kw[k] = _text_bool(k, raw[k])
        if "line" in raw:
            kw["lines"] = _parse_lines(raw["line"])
        if "roi" in raw:
            kw["regions"] = _parse_rois(raw["roi"])
        if "grid" in raw:
            kw["grid"] = _parse_grid(raw["grid"])
        if "expect" in raw:
            kw["expect"] = raw["expect"]
        if "calibrate" in raw:
            if "m_per_px" in raw:
                raise OptionError("calibrate", "give m_per_px or calibrate, not both")
            kw["m_per_px"] = _parse_calibrate(raw["calibrate"])
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        """Every option in its text form, JSON-ready; ``parse(o.to_dict()) == o``.

        Stable key order and finite numbers only: fit for storing a job and for
        fingerprinting a batch run.
        """
        e = self.expect
        return {
            "fps": self.fps,
            "start": self.start,
            "end": self.end,
            "step": self.step,
            "scale": self.scale,
            "max_frames": self.max_frames,
            "method": self.method,
            "params": {k: _json(v) for k, v in sorted(self.params.items())},
            "reference": self.reference,
            "camera": "none" if self.camera is None else self.camera,
            "compensate": self.compensate,
            "noise_floor": self.noise_floor,
            "smooth": self.smooth,
            "stats_step": self.stats_step,
            "workers": self.workers,
            "roi": [_region_text(r) for r in self.regions],
            "grid": None if self.grid is None else f"{self.grid[0]}x{self.grid[1]}",
            "objects": self.objects,
            "min_area": self.min_area,
            "min_speed": self.min_speed,
            "expect": None
            if e is None
            else _expect_text(e)
            if isinstance(e, Expectation)
            else {s: _expect_text(x) for s, x in e.items()},
            "alert_after": self.alert_after,
            "hysteresis": self.hysteresis,
            "m_per_px": self.m_per_px,
            "line": [_line_text(ln) for ln in self.lines],
            "count_bin": self.count_bin,
        }


def _json(v: Any) -> Any:
    return [_json(x) for x in v] if isinstance(v, tuple | list) else v


def _text_number(name: str, v: Any) -> Any:
    if isinstance(v, str):
        try:
            return float(v.strip())
        except ValueError:
            raise OptionError(name, f"{name} must be a number; got {_got(v)}") from None
    return v


def _text_whole(name: str, v: Any) -> Any:
    if isinstance(v, str):
        try:
            return int(v.strip())
        except ValueError:
            raise OptionError(name, f"{name} must be a whole number; got {_got(v)}") from None
    return v


def _text_bool(name: str, v: Any) -> Any:
    if isinstance(v, str):
        t = v.strip().lower()
        if t in ("true", "yes", "1", "on"):
            return True
        if t in ("false", "no", "0", "off"):
            return False
        raise OptionError(name, f"{name} must be true or false; got {_got(v)}")
    return v


def _parse_rois(roi: Any) -> tuple[Region, ...]:
    texts = [roi] if isinstance(roi, str | Region) else roi
    if not isinstance(texts, list | tuple):
        raise OptionError("roi", f"roi: give '[NAME=]x,y,w,h' texts; got {_got(roi)}")
    out = []
    for i, text in enumerate(texts):
        if isinstance(text, Region):
            out.append(text)
            continue
        if not isinstance(text, str):
            raise OptionError("roi", f"roi: give '[NAME=]x,y,w,h' texts; got {_got(text)}")
        try:
            reg = Region.parse(text)
        except FlowdirError as exc:
            raise OptionError("roi", str(exc)) from None
        except OverflowError:  # a rectangle's inf or 1e400, which cannot be rounded
            reg = None
        if reg is None or not all(
            math.isfinite(v) for v in reg.rect or [v for p in reg.polygon or () for v in p]
        ):
            raise OptionError("roi", f"roi {text!r}: the coordinates must be finite numbers")
        out.append(reg if reg.name else Region(f"roi{i + 1}", reg.rect, reg.polygon))
    return tuple(out)


def _line_text(ln: CountingLine) -> str:
    return f"{ln.name}=" + ",".join(_plain(v) for v in (ln.x1, ln.y1, ln.x2, ln.y2))


def _parse_lines(line: Any) -> tuple[CountingLine, ...]:
    texts = [line] if isinstance(line, str | CountingLine) else line
    if not isinstance(texts, list | tuple):
        raise OptionError("line", f"line: give 'NAME=x1,y1,x2,y2' texts; got {_got(line)}")
    out = []
    for i, text in enumerate(texts):
        if isinstance(text, CountingLine):
            out.append(text)
            continue
        if not isinstance(text, str):
            raise OptionError("line", f"line: give 'NAME=x1,y1,x2,y2' texts; got {_got(text)}")
        named = text if "=" in text else f"line{i + 1}={text}"
        try:
            out.append(CountingLine.parse(named))
        except FlowdirError as exc:
            raise OptionError("line", str(exc)) from None
    return tuple(out)


def _parse_grid(grid: Any) -> Any:
    if not isinstance(grid, str):
        return grid
    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", grid)
    if not m:
        raise OptionError("grid", f"grid {grid!r}: expected ROWSxCOLS, e.g. 2x3")
    return int(m.group(1)), int(m.group(2))


def _parse_calibrate(text: Any) -> float:
    try:
        x1, y1, x2, y2, metres = (float(v) for v in str(text).split(","))
    except ValueError:
        raise OptionError("calibrate", f"calibrate {text!r}: expected x1,y1,x2,y2,METRES") from None
    if not all(math.isfinite(v) for v in (x1, y1, x2, y2, metres)):
        raise OptionError("calibrate", f"calibrate {text!r}: numbers must be finite")
    try:
        return motion.metres_per_pixel((x1, y1), (x2, y2), metres)
    except FlowdirError as exc:
        raise OptionError("calibrate", str(exc)) from None


#: The names of :class:`AnalysisOptions`' fields.
FIELDS = tuple(f.name for f in dataclasses.fields(AnalysisOptions))


def resolve(options: AnalysisOptions | None, kwargs: dict[str, Any]) -> AnalysisOptions:
    """``options`` with keyword overrides: option fields replace, the others are
    method parameters (added to ``params``), as ``track(..., **params)`` took them."""
    fields = {k: v for k, v in kwargs.items() if k in FIELDS}
    params = {k: v for k, v in kwargs.items() if k not in FIELDS}
    if options is not None and not isinstance(options, AnalysisOptions):
        raise OptionError(
            "options", f"options must be an AnalysisOptions; got {type(options).__name__}"
        )
    if params:
        base = fields.get("params", options.params if options is not None else {})
        fields["params"] = {**dict(base or {}), **params}
    if options is None:
        return AnalysisOptions(**fields)
    if not fields:
        return options
    out = dataclasses.replace(options, **fields)
    if "expect" not in fields:  # the expectation was normalised before: keep saying so
        object.__setattr__(out, "notices", getattr(options, "notices", ()))
    return out


def check_line_in_frame(line: CountingLine, shape: tuple[float, float]) -> None:
    """An :class:`OptionError` (``line``) unless both ends of ``line`` lie in a frame of
    ``shape`` (H, W, source pixels; the last pixel's far edge included)."""
    h, w = shape
    xs, ys = (line.x1, line.x2), (line.y1, line.y2)
    if min(xs) < 0 or min(ys) < 0 or max(xs) > w or max(ys) > h:
        raise OptionError(
            "line",
            f"line {line.name} ({_line_text(line)}) reaches outside the {w:g}×{h:g} frame "
            f"(x 0–{w:g}, y 0–{h:g}, source pixels)",
        )


def check_in_frame(region: Region, shape: tuple[int, int]) -> None:
    """An :class:`OptionError` (``roi``) unless ``region`` lies wholly in a frame of
    ``shape`` (H, W): a region cut by the frame's edge would measure less than asked."""
    h, w = shape
    region.mask(shape)  # wholly outside: its own error
    if region.rect is not None:
        x, y, rw, rh = region.rect
        xs, ys = (x, x + rw), (y, y + rh)
    else:
        xs = tuple(p[0] for p in region.polygon or ())
        ys = tuple(p[1] for p in region.polygon or ())
    if min(xs) < 0 or min(ys) < 0 or max(xs) > w or max(ys) > h:
        raise OptionError(
            "roi",
            f"region {region.name or region.label} ({region.label}) reaches outside the "
            f"{w}×{h} frame (x 0–{w}, y 0–{h}, source pixels)",
        )
