"""``POST /api/v1/motion``: the calculator over HTTP (one vector or many).

The numbers all come from :func:`flowdir.motion.compute`; this module parses,
calls it and lays the answer out as JSON, adding what a page needs to draw the
result without knowing the angle conventions (screen unit vectors, the
direction formula).
"""

from __future__ import annotations

import functools
import math
import sys
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

from .. import motion
from .errors import ApiError, error_responses

__all__ = ["MAX_VECTORS", "MotionRequest", "motion_answer", "reference_screen", "router"]

#: Most vectors one request may carry.
MAX_VECTORS = 100_000
_INLINE = 1000  # longer lists are computed off the event loop

ReferenceName = Literal[tuple(motion.REFERENCES)]  # type: ignore[valid-type]
YAxisName = Literal[tuple(motion.Y_AXES)]  # type: ignore[valid-type]
RangeName = Literal[tuple(motion.ANGLE_RANGES)]  # type: ignore[valid-type]


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _numbers(v: Any) -> Any:
    """A JSON number or a non-empty list of numbers; strings and booleans are refused."""
    if v is None or _is_number(v):
        return v
    if isinstance(v, list):
        if not v:
            raise ValueError("must be a number or a non-empty list of numbers; got []")
        if len(v) > MAX_VECTORS:
            raise ValueError(f"at most {MAX_VECTORS} values per request; got {len(v)}")
        for i, x in enumerate(v):
            if not _is_number(x):
                raise ValueError(f"item {i} is {x!r}, not a number")
        return v
    raise ValueError(f"must be a number or a list of numbers; got {v!r}")


def _number(v: Any) -> Any:
    if v is None or _is_number(v):
        return v
    raise ValueError(f"must be a number; got {v!r}")


Numbers = Annotated[float | list[float], BeforeValidator(_numbers)]
Number = Annotated[float, BeforeValidator(_number)]


class MotionRequest(BaseModel):
    """Displacement(s) and the conventions to express them in.

    ``dx``, ``dy``, ``dt``, ``fps`` and ``sigma_px`` take a number or a list;
    lists must have one length, numbers apply to every vector.
    """

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {"dx": 15, "dy": -8, "dt": 0.04},
                {"dx": -10, "dy": 15, "fps": 30, "reference": "down-cw"},
                {"dx": [1, 0, -2], "dy": [0, 3, 0], "fps": 25, "sigma_px": 0.5},
            ]
        },
    )

    dx: Numbers = Field(description="Horizontal displacement, px; positive to the right.")
    dy: Numbers = Field(description="Vertical displacement, px; positive down when y_axis=down.")
    dt: Numbers | None = Field(None, description="Time between the two positions, s (> 0).")
    fps: Numbers | None = Field(None, description="Frame rate, 1/s, instead of dt.")
    reference: ReferenceName = Field(  # type: ignore[valid-type]
        "right-ccw",
        description="Where 0° lies on screen and which way angles turn: right-ccw (math), "
        "down-cw, up-cw (compass), …",
    )
    y_axis: YAxisName = Field(  # type: ignore[valid-type]
        "down", description="down: image coordinates (dy > 0 moves down); up: math."
    )
    range: RangeName = Field(  # type: ignore[valid-type]
        "signed", description="signed: (−180°, 180°]; unsigned: [0°, 360°)."
    )
    sigma_px: Numbers | None = Field(
        None, description="1σ error of each displacement component, px (≥ 0)."
    )
    sigma_dt: Number | None = Field(None, description="1σ error of the time step, s (≥ 0).")
    noise_floor: Number = Field(0.0, description="Displacements this short (px) count as none.")


def _lengths(req: MotionRequest) -> int | None:
    """The common list length (None when everything is a number)."""
    n, first = None, None
    for name in ("dx", "dy", "dt", "fps", "sigma_px"):
        value = getattr(req, name)
        if isinstance(value, list):
            if n is None:
                n, first = len(value), name
            elif len(value) != n:
                raise ApiError(
                    422,
                    f"{name} has {len(value)} values but {first} has {n}; lists must have "
                    "the same length (a single number applies to every vector)",
                    name,
                )
    return n


def _num(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _col(a: Any, n: int) -> list:
    arr = np.broadcast_to(np.asarray(a), (n,))
    if arr.dtype.kind == "f":
        return [_num(v) for v in arr.tolist()]
    return arr.tolist()


@functools.cache
def _projection(reference: str, y_axis: str) -> tuple[tuple[str, int, int], ...]:
    """For p (along 0°) and q (along +90°): (text, 0 for Δx or 1 for Δy, sign)."""
    out = []
    for term in motion.components(reference, y_axis):  # e.g. ("dx", "-dy")
        name = term.lstrip("-")
        sign = -1 if term.startswith("-") else 1
        text = ("−" if sign < 0 else "") + {"dx": "Δx", "dy": "Δy"}[name]
        out.append((text, ("dx", "dy").index(name), sign))
    return tuple(out)


def _direction_formula(reference: str, y_axis: str, dx: float, dy: float) -> dict[str, Any]:
    """θ = atan2(q, p): p is the displacement along 0°, q along +90° (as text and px)."""
    formula: dict[str, Any] = {}
    for key, (text, index, sign) in zip("pq", _projection(reference, y_axis), strict=True):
        formula[key], formula[f"{key}_px"] = text, sign * (dx, dy)[index] + 0.0
    return formula


def _unit(reference: str, angle: float) -> list[float]:
    ux, uy = motion.unit_vector(angle, reference=reference, y_axis="down")
    return [round(float(ux), 12) + 0.0, round(float(uy), 12) + 0.0]


@functools.cache
def _reference_screen(reference: str) -> tuple[list[float], list[float], str]:
    return _unit(reference, 0.0), _unit(reference, 90.0), motion.REFERENCES[reference].turn


def reference_screen(reference: str) -> dict[str, Any]:
    """Where a reference's 0° and +90° point on screen (x right, y down, as in SVG)."""
    zero, plus90, turn = _reference_screen(reference)
    return {"zero": list(zero), "plus90": list(plus90), "turn": turn}


def _screen(reference: str, direction: float | None) -> dict[str, Any]:
    """What a dial needs: the reference on screen, the motion's unit vector and half-angle."""
    out = reference_screen(reference)
    out["vector"] = None if direction is None else _unit(reference, direction)
    out["half"] = None if direction is None else _unit(reference, direction / 2)
    return out


def _check_fps(fps: float | list[float] | None) -> None:
    """A frame rate whose frame time (1/fps) is a finite number of seconds."""
    for v in fps if isinstance(fps, list) else () if fps is None else (fps,):
        if not (math.isfinite(v) and v > 0):
            raise ApiError(422, f"fps must be a finite number > 0 frames per second; got {v!r}",
                           "fps")  # fmt: skip
        if v < 1.0 / sys.float_info.max:
            raise ApiError(422, f"fps {v!r} is too small: a frame would last forever", "fps")


def motion_answer(req: MotionRequest) -> dict[str, Any]:
    """The JSON answer for a request (see the module docstring)."""
    n = _lengths(req)
    _check_fps(req.fps)
    m = motion.compute(
        req.dx,
        req.dy,
        dt=req.dt,
        fps=req.fps,
        reference=req.reference,
        y_axis=req.y_axis,
        angle_range=req.range,
        noise_floor=req.noise_floor,
        sigma_px=req.sigma_px,
        sigma_dt=req.sigma_dt,
    )
    step = motion.resolve_dt(req.dt, req.fps)
    sig = req.sigma_px is not None
    if n is None:
        out = m.to_dict()
        out.update(
            dx=float(req.dx),
            dy=float(req.dy),
            dt=None if step is None else float(step),
            fps=None if req.fps is None else float(req.fps),
            per_frame=m.per_frame,
            length_px=float(m.speed) * (1.0 if step is None else float(step)),
            formula=_direction_formula(req.reference, req.y_axis, req.dx, req.dy),
            screen=_screen(req.reference, out["direction_deg"]),
        )
        return out
    ref = motion.REFERENCES[m.reference]
    deg = motion.to_degrees(m.direction, m.units)
    out = {
        "count": n,
        "speed_unit": m.speed_unit,
        "reference": m.reference,
        "reference_label": ref.label,
        "y_axis": m.y_axis,
        "range": m.angle_range,
        "per_frame": m.per_frame,
        "dt": None if step is None else _col(step, n),
        "vx": _col(m.vx, n),
        "vy": _col(m.vy, n),
        "speed": _col(m.speed, n),
        "direction_deg": _col(deg, n),
        "moving": _col(m.moving, n),
        "compass": _col(m.compass(8), n),
    }
    if sig:
        out["speed_sigma"] = _col(m.speed_sigma, n)
        out["direction_sigma_deg"] = _col(motion.to_degrees(m.direction_sigma, m.units), n)
        out["direction_determined"] = _col(m.determined, n)
        out["vx_sigma"] = _col(m.vx_sigma, n)
        out["vy_sigma"] = _col(m.vy_sigma, n)
    return out


router = APIRouter(prefix="/api/v1", tags=["calculator"])


@router.post(
    "/motion",
    summary="Velocity, speed and direction of displacements",
    responses={
        200: {"description": "One object for numbers; columns (lists) for lists."},
        **error_responses(400, 413, 422),
    },
)
async def post_motion(req: MotionRequest) -> JSONResponse:
    # One vector costs ~0.1 ms of numpy, less than a hop to the thread pool; long
    # lists go there so that they do not hold up the event loop.
    if any(isinstance(v, list) and len(v) > _INLINE for v in (req.dx, req.dy)):
        return JSONResponse(await run_in_threadpool(motion_answer, req))
    return JSONResponse(motion_answer(req))
