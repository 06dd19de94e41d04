"""The direction calculator: displacement → velocity, speed and direction.

Every angle in flowdir is computed here. Other modules pass displacements or
vectors in and get angles out; none of them calls ``arctan2`` itself.

Conventions
-----------
* ``dx``, ``dy`` are displacements in **pixels**. With ``y_axis="down"`` (the
  default, image/pixel coordinates) ``dy > 0`` means the thing moved *down* on
  screen; with ``y_axis="up"`` (math coordinates) ``dy > 0`` means up.
* ``vx``, ``vy`` are in px/s (px/frame when neither ``dt`` nor ``fps`` is given)
  and stay in the input's axes: ``vy`` points the way ``dy`` points.
* A *reference* names where 0° lies on screen and which way positive angles turn
  as seen on screen: ``"<zero>-<turn>"`` with zero ∈ {right, up, left, down} and
  turn ∈ {ccw, cw}. ``right-ccw`` is the mathematician's angle drawn on screen,
  ``up-cw`` a compass bearing, ``right-cw`` what OpenCV's ``cartToPolar`` gives
  on image coordinates.
* ``angle_range="signed"`` gives (−180°, 180°], ``"unsigned"`` gives [0°, 360°).
* Zero motion (or a displacement no longer than ``noise_floor`` pixels) has no
  direction: NaN, with ``moving`` False. It is never reported as 0°.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "REFERENCES",
    "FlowdirError",
    "Motion",
    "Reference",
    "angle_difference",
    "compass",
    "components",
    "compute",
    "convert",
    "describe",
    "direction",
    "from_image_y",
    "metres_per_pixel",
    "polar",
    "resolve_dt",
    "speed",
    "to_radians",
    "unit_vector",
    "velocity",
]

YAxis = Literal["down", "up"]
AngleRange = Literal["signed", "unsigned"]
Units = Literal["deg", "rad"]

Y_AXES = ("down", "up")
ANGLE_RANGES = ("signed", "unsigned")
UNITS = ("deg", "rad")

#: A direction is "determined" when the displacement is this many σ long: the
#: first-order direction error is then below 1/3 rad (19°) and the linearisation holds.
DETERMINED_SNR = 3.0


class FlowdirError(ValueError):
    """Bad input to flowdir. The message names the argument and what is allowed."""


# --- references --------------------------------------------------------------

# Screen axes: x to the right, u upwards. A unit vector on screen as (x, u).
_ZERO_VECTORS = {"right": (1, 0), "up": (0, 1), "left": (-1, 0), "down": (0, -1)}
_ZERO_SCREEN_DEG = {"right": 0.0, "up": 90.0, "left": 180.0, "down": 270.0}


@dataclass(frozen=True)
class Reference:
    """Where 0° lies on screen and which way positive angles turn on screen."""

    name: str
    zero: str
    turn: str

    @property
    def label(self) -> str:
        turn = "counter-clockwise" if self.turn == "ccw" else "clockwise"
        return f"0° = {self.zero}, positive {turn} on screen"

    @property
    def sign(self) -> int:
        """+1 when positive angles turn counter-clockwise on screen."""
        return 1 if self.turn == "ccw" else -1


REFERENCES: dict[str, Reference] = {
    f"{zero}-{turn}": Reference(f"{zero}-{turn}", zero, turn)
    for zero in ("right", "up", "left", "down")
    for turn in ("ccw", "cw")
}


def _choice(name: str, value: Any, allowed: tuple[str, ...] | list[str]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise FlowdirError(f"{name}={value!r} is not allowed; choose one of: {', '.join(allowed)}")
    return value


def _reference(reference: str | Reference) -> Reference:
    if isinstance(reference, Reference):
        return reference
    return REFERENCES[_choice("reference", reference, list(REFERENCES))]


@functools.lru_cache(maxsize=32)
def _projection(ref: Reference, y_axis: str) -> tuple[tuple[int, int], tuple[int, int]]:
    """How (p, q) — the components along 0° and along +90° — are taken from (dx, dy).

    Returns ((index, sign), (index, sign)) with index 0 for dx and 1 for dy, so
    that the direction is simply ``atan2(q, p)``.
    """
    zx, zu = _ZERO_VECTORS[ref.zero]
    tx, tu = (-zu, zx) if ref.turn == "ccw" else (zu, -zx)
    u_sign = -1 if y_axis == "down" else 1  # screen-up component is -dy in image axes

    def pick(vx: int, vu: int) -> tuple[int, int]:
        return (0, vx) if vx else (1, vu * u_sign)

    return pick(zx, zu), pick(tx, tu)


def components(reference: str = "right-ccw", y_axis: YAxis = "down") -> tuple[str, str]:
    """The two components a reference reads from (dx, dy): direction = atan2(q, p).

    ``p`` is the displacement along the reference's 0° and ``q`` along its +90°,
    written in terms of ``dx`` and ``dy`` (for showing the formula to people).

    Examples
    --------
    >>> components("right-ccw"), components("down-cw"), components("right-ccw", "up")
    (('dx', '-dy'), ('dy', '-dx'), ('dx', 'dy'))
    """
    ref = _reference(reference)
    (pi, ps), (qi, qs) = _projection(ref, _choice("y_axis", y_axis, Y_AXES))
    names = ("dx", "dy")
    return (("" if ps > 0 else "-") + names[pi], ("" if qs > 0 else "-") + names[qi])


# --- validation ----------------------------------------------------------------


def _finite_positive(name: str, value: ArrayLike, unit: str) -> NDArray[np.float64] | float:
    if _plain(value):
        v = float(value)
        if not (math.isfinite(v) and v > 0):
            raise FlowdirError(f"{name} must be a finite number > 0 {unit}; got {v}")
        return v
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise FlowdirError(f"{name} must be a number > 0 {unit}; got {value!r}") from None
    if arr.size == 0:
        raise FlowdirError(f"{name} is empty")
    bad = ~np.isfinite(arr) | (arr <= 0)
    if bad.any():
        where = "" if arr.ndim == 0 else f" at index {np.argwhere(bad)[0].tolist()}"
        got = arr[bad].flat[0]
        raise FlowdirError(f"{name} must be a finite number > 0 {unit}; got {got}{where}")
    return float(arr) if arr.ndim == 0 else arr


def resolve_dt(dt: ArrayLike | None = None, fps: ArrayLike | None = None) -> Any:
    """The time step in seconds from exactly one of ``dt`` (s) or ``fps`` (1/s).

    Returns None when both are None (results are then per frame).

    Raises
    ------
    FlowdirError
        If both are given, or a value is not finite and > 0.
    """
    if dt is not None and fps is not None:
        raise FlowdirError("give either dt (seconds) or fps (frames per second), not both")
    if dt is not None:
        return _finite_positive("dt", dt, "seconds")
    if fps is not None:
        return 1.0 / _finite_positive("fps", fps, "frames per second")
    return None


def _float_dtype(*values: Any) -> np.dtype:
    arrays = [v for v in values if isinstance(v, np.ndarray | np.generic)]
    dt = np.result_type(*arrays, np.float32) if arrays else np.dtype(np.float64)
    if not np.issubdtype(dt, np.floating):
        dt = np.dtype(np.float64)
    return dt if dt.itemsize >= 4 else np.dtype(np.float32)


def _displacements(dx: ArrayLike, dy: ArrayLike, *extra: Any) -> tuple[Any, ...]:
    """dx, dy (and extra per-element arrays) as flat arrays of one float dtype and shape."""
    try:
        dtype = _float_dtype(dx, dy)
        arrs = [np.asarray(dx, dtype=dtype), np.asarray(dy, dtype=dtype)]
    except (TypeError, ValueError) as exc:
        raise FlowdirError(f"dx and dy must be numbers or numeric arrays ({exc})") from None
    others = [np.asarray(e) for e in extra if e is not None and np.ndim(e) > 0]
    try:
        shape = np.broadcast_shapes(*(a.shape for a in arrs), *(o.shape for o in others))
    except ValueError:
        shapes = ", ".join(str(a.shape) for a in (*arrs, *others))
        raise FlowdirError(f"dx, dy (and dt/fps/sigma) shapes do not broadcast: {shapes}") from None
    flat = []
    for a in arrs:
        if a.shape != shape:
            a = np.broadcast_to(a, shape)
        flat.append(np.ascontiguousarray(a).reshape(-1))
    return shape, dtype, flat[0], flat[1]


def _per_element(value: Any, shape: tuple[int, ...]) -> Any:
    """A scalar stays a float; an array is broadcast to ``shape`` and flattened."""
    if value is None or np.ndim(value) == 0:
        return value
    return np.ascontiguousarray(np.broadcast_to(value, shape)).reshape(-1)


def _check_floor(noise_floor: float) -> float:
    try:
        floor = float(noise_floor)
    except (TypeError, ValueError):
        raise FlowdirError(f"noise_floor must be a number of pixels; got {noise_floor!r}") from None
    if not math.isfinite(floor) or floor < 0:
        raise FlowdirError(f"noise_floor must be a finite number ≥ 0 pixels; got {noise_floor!r}")
    return floor


def _non_finite(
    name_p: str, name_q: str, p: np.ndarray, q: np.ndarray, offset: int
) -> FlowdirError:
    for name, arr in ((name_p, p), (name_q, q)):
        bad = ~np.isfinite(arr)
        if bad.any():
            return FlowdirError(
                f"{name} must be finite; got {arr[bad][0]} at index {offset + int(bad.argmax())}"
            )
    return FlowdirError("dx and dy are too large: their length overflows the float type")


# --- the kernel ----------------------------------------------------------------

_SPEED_OVERFLOW = "the speed overflows the float type: the displacement is too large for dt"
_CHUNK = 1 << 14  # elements per block: keeps every temporary in L1/L2 cache


def polar(
    dx: ArrayLike,
    dy: ArrayLike,
    *,
    dt: ArrayLike | None = None,
    fps: ArrayLike | None = None,
    reference: str = "right-ccw",
    y_axis: YAxis = "down",
    angle_range: AngleRange = "signed",
    units: Units = "deg",
    noise_floor: float = 0.0,
) -> tuple[Any, Any, Any]:
    """Speed, direction and the moving mask of displacements, in one pass.

    Parameters
    ----------
    dx, dy : array_like
        Displacement in pixels (scalars or arrays that broadcast). ``dy`` points
        down on screen with ``y_axis="down"``, up with ``y_axis="up"``.
    dt, fps : array_like, optional
        Exactly one of the time step in seconds or the frame rate. Without
        either, speed is in px/frame.
    reference : str
        Where 0° lies and which way angles turn on screen, e.g. ``"right-ccw"``,
        ``"down-cw"``, ``"up-cw"`` (compass). See :data:`REFERENCES`.
    y_axis : {"down", "up"}
        Which way ``dy > 0`` points on screen.
    angle_range : {"signed", "unsigned"}
        (−180°, 180°] or [0°, 360°).
    units : {"deg", "rad"}
        Unit of the direction.
    noise_floor : float
        Displacements of this length (px) or less count as not moving.

    Returns
    -------
    speed : ndarray or scalar
        |d| / dt in px/s (px/frame without dt/fps); float32 in stays float32.
    direction : ndarray or scalar
        The direction under ``reference``; NaN where not moving.
    moving : ndarray or bool
        True where |d| > noise_floor.

    Raises
    ------
    FlowdirError
        For a bad reference, y_axis, range, units, dt/fps or non-finite input.

    Examples
    --------
    >>> s, d, m = polar(15, -8, dt=0.04)
    >>> round(float(s), 6), round(float(d), 2), bool(m)
    (425.0, 28.07, True)
    """
    ref = _reference(reference)
    y_axis = _choice("y_axis", y_axis, Y_AXES)
    angle_range = _choice("angle_range", angle_range, ANGLE_RANGES)
    units = _choice("units", units, UNITS)
    floor = _check_floor(noise_floor)
    step = resolve_dt(dt, fps)
    if _plain(dx) and _plain(dy) and (step is None or isinstance(step, float)):
        return _polar_one(float(dx), float(dy), step, ref, y_axis, angle_range, units, floor)
    shape, dtype, fx, fy = _displacements(dx, dy, step)
    inv_dt = None if step is None else 1.0 / np.asarray(step, dtype=np.float64)
    inv_dt = _per_element(inv_dt if inv_dt is None or inv_dt.ndim else float(inv_dt), shape)

    (pi, ps), (qi, qs) = _projection(ref, y_axis)
    src, names = (fx, fy), ("dx", "dy")
    P, Q = src[pi], src[qi]
    n = P.size
    spd = np.empty(n, dtype)
    ang = np.empty(n, dtype)
    mov = np.empty(n, bool)
    half = 180.0 if units == "deg" else math.pi
    scale = 180.0 / math.pi if units == "deg" else 1.0
    bp = np.empty(min(n, _CHUNK), dtype)
    bq = np.empty(min(n, _CHUNK), dtype)
    mask = np.empty(min(n, _CHUNK), bool)

    for lo in range(0, n, _CHUNK):
        hi = min(lo + _CHUNK, n)
        k = hi - lo
        p = P[lo:hi] if ps > 0 else np.negative(P[lo:hi], out=bp[:k])
        q = Q[lo:hi] if qs > 0 else np.negative(Q[lo:hi], out=bq[:k])
        s, d, m, w = spd[lo:hi], ang[lo:hi], mov[lo:hi], mask[:k]
        np.hypot(p, q, out=s)
        if not np.isfinite(s).all():
            raise _non_finite(names[pi], names[qi], P[lo:hi], Q[lo:hi], lo)
        np.greater(s, floor, out=m)
        np.arctan2(q, p, out=d)
        if scale != 1.0:
            np.multiply(d, scale, out=d)
        # atan2 gives −π for q = −0 and float rounding can land just below −π:
        # both are the same direction as +π, which the half-open range wants.
        np.less_equal(d, -half, out=w)
        np.copyto(d, half, where=w)
        if angle_range == "unsigned":
            np.less(d, 0, out=w)
            np.add(d, 2 * half, out=d, where=w)
            np.greater_equal(d, 2 * half, out=w)
            np.copyto(d, 0, where=w)
        np.logical_not(m, out=w)
        np.copyto(d, np.nan, where=w)
        if inv_dt is not None:
            with np.errstate(over="ignore"):
                np.multiply(s, inv_dt if np.ndim(inv_dt) == 0 else inv_dt[lo:hi], out=s)
            if not np.isfinite(s).all():
                raise FlowdirError(_SPEED_OVERFLOW)

    return spd.reshape(shape)[()], ang.reshape(shape)[()], mov.reshape(shape)[()]


def _plain(v: Any) -> bool:
    """A Python int or float (not bool, not numpy): the one-vector fast path applies."""
    return type(v) in (int, float)


def _polar_one(
    x: float,
    y: float,
    step: float | None,
    ref: Reference,
    y_axis: str,
    angle_range: str,
    units: str,
    floor: float,
) -> tuple[Any, Any, Any]:
    """:func:`polar` for one vector: the same operations on numpy float64 scalars, without
    the array machinery (a web request computes one vector)."""
    (pi, ps), (qi, qs) = _projection(ref, y_axis)
    src = (np.float64(x), np.float64(y))
    p = src[pi] if ps > 0 else -src[pi]
    q = src[qi] if qs > 0 else -src[qi]
    s = np.hypot(p, q)
    if not np.isfinite(s):
        names = ("dx", "dy")
        for name, v in zip(names, (x, y), strict=True):
            if not math.isfinite(v):
                raise FlowdirError(f"{name} must be finite; got {v}")
        raise FlowdirError("dx and dy are too large: their length overflows the float type")
    moving = s > floor
    half = 180.0 if units == "deg" else math.pi
    d = np.arctan2(q, p)
    if units == "deg":
        d = d * (180.0 / math.pi)
    if d <= -half:
        d = np.float64(half)
    if angle_range == "unsigned":
        if d < 0:
            d = d + 2 * half
        if d >= 2 * half:
            d = np.float64(0.0)
    if not moving:
        d = np.float64(np.nan)
    if step is not None:
        with np.errstate(over="ignore"):
            s = s * (1.0 / step)
        if not np.isfinite(s):
            raise FlowdirError(_SPEED_OVERFLOW)
    return s, d, np.bool_(moving)


def direction(
    dx: ArrayLike,
    dy: ArrayLike,
    *,
    reference: str = "right-ccw",
    y_axis: YAxis = "down",
    angle_range: AngleRange = "signed",
    units: Units = "deg",
    noise_floor: float = 0.0,
) -> Any:
    """Direction of displacements under ``reference``; NaN where not moving.

    See :func:`polar` for the parameters.

    Examples
    --------
    >>> round(float(direction(-10, 15, reference="down-cw")), 2)
    33.69
    """
    return polar(
        dx,
        dy,
        reference=reference,
        y_axis=y_axis,
        angle_range=angle_range,
        units=units,
        noise_floor=noise_floor,
    )[1]


def speed(
    dx: ArrayLike, dy: ArrayLike, *, dt: ArrayLike | None = None, fps: ArrayLike | None = None
) -> Any:
    """Speed |d| / dt in px/s (px/frame without ``dt`` or ``fps``).

    Examples
    --------
    >>> float(speed(3, 4, fps=10))
    50.0
    """
    step = resolve_dt(dt, fps)
    shape, _dtype, fx, fy = _displacements(dx, dy, step)
    s = np.hypot(fx, fy)
    if not np.isfinite(s).all():
        raise _non_finite("dx", "dy", fx, fy, 0)
    if step is not None:
        s /= _per_element(step, shape)
    return s.reshape(shape)[()]


def velocity(
    dx: ArrayLike, dy: ArrayLike, *, dt: ArrayLike | None = None, fps: ArrayLike | None = None
) -> tuple[Any, Any]:
    """Velocity components (vx, vy) = (dx, dy) / dt in px/s, in the input's axes.

    Without ``dt`` or ``fps`` the result is px/frame (a copy of dx, dy as floats).

    Examples
    --------
    >>> vx, vy = velocity(15, -8, dt=0.04)
    >>> float(vx), float(vy)
    (375.0, -200.0)
    """
    step = resolve_dt(dt, fps)
    if _plain(dx) and _plain(dy) and (step is None or isinstance(step, float)):
        v = [np.float64(dx), np.float64(dy)]
        for name, c in zip(("dx", "dy"), v, strict=True):
            if not np.isfinite(c):
                raise FlowdirError(f"{name} must be finite; got {c}")
        if step is not None:
            with np.errstate(over="ignore"):
                v = [c / step for c in v]
        if not (np.isfinite(v[0]) and np.isfinite(v[1])):
            raise FlowdirError(_SPEED_OVERFLOW)
        return v[0], v[1]
    shape, dtype, fx, fy = _displacements(dx, dy, step)
    for name, arr in (("dx", fx), ("dy", fy)):
        if not np.isfinite(arr).all():
            raise _non_finite(name, name, arr, arr, 0)
    if step is None:
        return fx.copy().reshape(shape)[()], fy.copy().reshape(shape)[()]
    step = _per_element(step, shape)
    with np.errstate(over="ignore"):
        vx = (fx / step).astype(dtype, copy=False)
        vy = (fy / step).astype(dtype, copy=False)
    if not (np.isfinite(vx).all() and np.isfinite(vy).all()):
        raise FlowdirError(_SPEED_OVERFLOW)
    return vx.reshape(shape)[()], vy.reshape(shape)[()]


# --- the whole calculation -------------------------------------------------------


@dataclass(frozen=True)
class Motion:
    """What :func:`compute` returns. Arrays (or scalars) of one shape and dtype.

    Attributes
    ----------
    vx, vy : velocity in ``speed_unit``, in the input's axes (vy points like dy).
    speed : |v| in ``speed_unit``.
    direction : angle under ``reference`` in ``units``; NaN where not moving.
    moving : True where the displacement is longer than the noise floor.
    direction_sigma, speed_sigma, vx_sigma, vy_sigma : first-order 1σ uncertainties
        (None without σ).
    determined : True where the displacement is at least ``DETERMINED_SNR`` σ
        long, so the direction means something (None without σ).
    """

    vx: Any
    vy: Any
    speed: Any
    direction: Any
    moving: Any
    reference: str
    y_axis: str
    angle_range: str
    units: str
    per_frame: bool
    direction_sigma: Any = None
    speed_sigma: Any = None
    determined: Any = None
    vx_sigma: Any = None
    vy_sigma: Any = None

    @property
    def speed_unit(self) -> str:
        return "px/frame" if self.per_frame else "px/s"

    def description(self, decimals: int = 1) -> str:
        """Plain words for a single result (see :func:`describe`)."""
        return describe(
            self.direction, reference=self.reference, units=self.units, decimals=decimals
        )

    def compass(self, points: int = 8) -> Any:
        return compass(self.direction, reference=self.reference, units=self.units, points=points)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict of a single (scalar) result. Undefined angles are None."""
        if np.ndim(self.speed) != 0:
            raise FlowdirError("to_dict() needs a single result; index the arrays first")

        def num(v: Any) -> float | None:
            return None if v is None or not math.isfinite(float(v)) else float(v)

        deg = to_degrees(self.direction, self.units)
        out: dict[str, Any] = {
            "vx": num(self.vx),
            "vy": num(self.vy),
            "speed": num(self.speed),
            "speed_unit": self.speed_unit,
            "direction_deg": num(deg),
            "moving": bool(self.moving),
            "description": self.description(),
            "compass": self.compass(8),
            "compass16": self.compass(16),
            "reference": self.reference,
            "reference_label": REFERENCES[self.reference].label,
            "y_axis": self.y_axis,
            "range": self.angle_range,
        }
        if self.speed_sigma is not None:
            out["speed_sigma"] = num(self.speed_sigma)
            out["vx_sigma"] = num(self.vx_sigma)
            out["vy_sigma"] = num(self.vy_sigma)
            out["direction_sigma_deg"] = num(to_degrees(self.direction_sigma, self.units))
            out["direction_determined"] = bool(self.determined)
        return out


def compute(
    dx: ArrayLike,
    dy: ArrayLike,
    *,
    dt: ArrayLike | None = None,
    fps: ArrayLike | None = None,
    reference: str = "right-ccw",
    y_axis: YAxis = "down",
    angle_range: AngleRange = "signed",
    units: Units = "deg",
    noise_floor: float = 0.0,
    sigma_px: ArrayLike | None = None,
    sigma_dt: ArrayLike | None = None,
) -> Motion:
    """Velocity, speed and direction of a displacement, with optional uncertainty.

    Parameters
    ----------
    dx, dy : array_like
        Displacement in pixels; ``dy`` down on screen unless ``y_axis="up"``.
    dt, fps : array_like, optional
        Exactly one of the time step (s) or frame rate (1/s). Without either the
        results are per frame (``per_frame=True``, speed in px/frame).
    reference, y_axis, angle_range, units, noise_floor
        As in :func:`polar`.
    sigma_px : array_like, optional
        1σ error of each displacement component, px (isotropic, independent).
    sigma_dt : array_like, optional
        1σ error of the time step, s. Needs ``dt`` or ``fps``.

    Returns
    -------
    Motion

    Notes
    -----
    First-order propagation: with ``d = |(dx, dy)|`` and ``v = d / dt``,
    ``σ_v² = (σ_px / dt)² + (v σ_dt / dt)²``, likewise ``σ_vx`` with ``vx`` for
    ``v``, and ``σ_θ = σ_px / d`` (radians);
    the direction does not depend on dt. ``determined`` is ``d ≥ 3 σ_px``.

    Examples
    --------
    >>> m = compute(15, -8, dt=0.04)
    >>> float(m.vx), float(m.vy), float(m.speed), round(float(m.direction), 2)
    (375.0, -200.0, 425.0, 28.07)
    >>> m.description()
    'up and to the right, 28.1° above horizontal'
    """
    step = resolve_dt(dt, fps)
    if sigma_dt is not None and step is None:
        raise FlowdirError("sigma_dt needs dt or fps: without a time step there is nothing to vary")
    spd, ang, mov = polar(
        dx,
        dy,
        dt=step,
        reference=reference,
        y_axis=y_axis,
        angle_range=angle_range,
        units=units,
        noise_floor=noise_floor,
    )
    vx, vy = velocity(dx, dy, dt=step)
    sig_d = sig_v = det = sig_vx = sig_vy = None
    if sigma_px is not None:
        sp = _nonnegative("sigma_px", sigma_px)
        st = 0.0 if sigma_dt is None else _nonnegative("sigma_dt", sigma_dt)
        dtype = np.asarray(spd).dtype
        step_ = 1.0 if step is None else np.asarray(step)
        length = np.asarray(spd) * step_
        with np.errstate(divide="ignore", invalid="ignore"):
            sig_theta = np.where(np.asarray(mov), sp / length, np.nan)
            sig_v = np.hypot(sp / step_, np.asarray(spd) * st / step_)
            sig_vx = np.hypot(sp / step_, np.asarray(vx) * st / step_)
            sig_vy = np.hypot(sp / step_, np.asarray(vy) * st / step_)
        sig_d = sig_theta * (180.0 / math.pi) if units == "deg" else sig_theta
        det = np.asarray(mov) & (length >= DETERMINED_SNR * np.asarray(sp))
        sig_d = np.asarray(sig_d, dtype)[()]
        sig_v = np.asarray(sig_v, dtype)[()]
        det = np.asarray(det)[()]
        sig_vx = np.asarray(sig_vx, dtype)[()]
        sig_vy = np.asarray(sig_vy, dtype)[()]
    return Motion(
        vx=vx,
        vy=vy,
        speed=spd,
        direction=ang,
        moving=mov,
        reference=_reference(reference).name,
        y_axis=y_axis,
        angle_range=angle_range,
        units=units,
        per_frame=step is None,
        direction_sigma=sig_d,
        speed_sigma=sig_v,
        determined=det,
        vx_sigma=sig_vx,
        vy_sigma=sig_vy,
    )


def _nonnegative(name: str, value: ArrayLike) -> Any:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise FlowdirError(f"{name} must be a number ≥ 0; got {value!r}") from None
    if (~np.isfinite(arr) | (arr < 0)).any():
        raise FlowdirError(f"{name} must be finite and ≥ 0; got {value!r}")
    return arr[()]


# --- converting, describing ------------------------------------------------------


def to_degrees(angle: Any, units: str) -> Any:
    """An angle in ``units`` ("deg" or "rad") expressed in degrees."""
    if angle is None:
        return None
    return angle if _choice("units", units, UNITS) == "deg" else np.degrees(angle)


def to_radians(angle: Any, units: str) -> Any:
    """An angle in ``units`` ("deg" or "rad") expressed in radians."""
    return np.radians(angle) if _choice("units", units, UNITS) == "deg" else np.asarray(angle)[()]


def _screen_deg(direction: ArrayLike, ref: Reference, units: str) -> Any:
    """Counter-clockwise screen angle from the right, in degrees."""
    deg = np.asarray(to_degrees(np.asarray(direction, dtype=float), units))
    return _ZERO_SCREEN_DEG[ref.zero] + ref.sign * deg


def _wrap(deg: Any, angle_range: str) -> Any:
    if np.ndim(deg) == 0:  # one angle: plain float arithmetic, same result as below
        x = float(deg) % 360.0
        x = 0.0 if x >= 360.0 else x
        return np.float64(x - 360.0 if angle_range == "signed" and x > 180.0 else x)
    out = np.mod(deg, 360.0)
    out = np.where(out >= 360.0, 0.0, out)
    if angle_range == "signed":
        out = np.where(out > 180.0, out - 360.0, out)
    return out


def convert(
    angle: ArrayLike,
    *,
    from_reference: str,
    to_reference: str,
    units: Units = "deg",
    angle_range: AngleRange = "signed",
) -> Any:
    """Express directions given under one reference under another.

    References are defined on screen, so the y-axis plays no part here.

    Examples
    --------
    >>> float(convert(28.07, from_reference="right-ccw", to_reference="up-cw"))
    61.93
    """
    src, dst = _reference(from_reference), _reference(to_reference)
    angle_range = _choice("angle_range", angle_range, ANGLE_RANGES)
    phi = _screen_deg(angle, src, units)
    deg = _wrap(dst.sign * (phi - _ZERO_SCREEN_DEG[dst.zero]), angle_range)
    if _choice("units", units, UNITS) == "rad":
        deg = np.radians(deg)
    return np.asarray(deg)[()]


def angle_difference(a: ArrayLike, b: ArrayLike, *, units: Units = "deg") -> Any:
    """Signed smallest turn from ``b`` to ``a``, in (−180°, 180°] (or radians).

    Both angles must be in the same reference; the sign follows its turn.

    Examples
    --------
    >>> float(angle_difference(-170, 170)), float(angle_difference(10, 350))
    (20.0, 20.0)
    """
    half = 180.0 if _choice("units", units, UNITS) == "deg" else math.pi
    d = np.mod(np.asarray(a, dtype=float) - np.asarray(b, dtype=float) + half, 2 * half) - half
    return np.where(d == -half, half, d)[()]


def metres_per_pixel(p0: tuple[float, float], p1: tuple[float, float], distance_m: float) -> float:
    """Scale from a two-point calibration: two pixels ``distance_m`` metres apart.

    Examples
    --------
    >>> metres_per_pixel((0, 0), (300, 400), 10.0)
    0.02
    """
    px = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
    if not (px > 0 and math.isfinite(px)):
        raise FlowdirError("calibration points must be two different pixels")
    if not (distance_m > 0 and math.isfinite(distance_m)):
        raise FlowdirError(f"calibration distance must be > 0 metres; got {distance_m!r}")
    return distance_m / px


def from_image_y(dy: Any, y_axis: YAxis) -> Any:
    """``dy`` measured in image axes (down on screen), expressed along ``y_axis``."""
    return dy if _choice("y_axis", y_axis, Y_AXES) == "down" else -dy


def unit_vector(
    angle: ArrayLike, *, reference: str = "right-ccw", y_axis: YAxis = "down", units: Units = "deg"
) -> tuple[Any, Any]:
    """The unit displacement (ux, uy) that points along ``angle``; uy follows ``y_axis``."""
    phi = np.radians(_screen_deg(angle, _reference(reference), units))
    u_sign = -1.0 if _choice("y_axis", y_axis, Y_AXES) == "down" else 1.0
    return np.cos(phi)[()], (u_sign * np.sin(phi))[()]


_COMPASS16 = (
    "N",
    "NNE",
    "NE",
    "ENE",
    "E",
    "ESE",
    "SE",
    "SSE",
    "S",
    "SSW",
    "SW",
    "WSW",
    "W",
    "WNW",
    "NW",
    "NNW",
)


def compass(
    angle: ArrayLike, *, reference: str = "right-ccw", units: Units = "deg", points: int = 8
) -> Any:
    """8- or 16-point compass name (N = up on screen); "" where undefined.

    Examples
    --------
    >>> compass(28.07), compass(28.07, points=16)
    ('NE', 'ENE')
    """
    if points not in (8, 16):
        raise FlowdirError(f"points={points!r} is not allowed; choose one of: 8, 16")
    if np.ndim(angle) == 0:
        b = float(
            convert(
                angle,
                from_reference=_reference(reference).name,
                to_reference="up-cw",
                units=units,
                angle_range="unsigned",
            )
        )
        b = float(to_degrees(b, units))
        if not math.isfinite(b):
            return ""
        return _COMPASS16[:: 16 // points][int(np.round(b / (360 / points))) % points]
    bearing = np.asarray(
        convert(
            angle,
            from_reference=_reference(reference).name,
            to_reference="up-cw",
            units=units,
            angle_range="unsigned",
        )
    )
    bearing = to_degrees(bearing, units)
    names = np.array((*_COMPASS16[:: 16 // points], ""))
    finite = np.isfinite(bearing)
    idx = np.where(
        finite, np.round(np.where(finite, bearing, 0) / (360 / points)) % points, points
    ).astype(int)
    out = names[idx]
    return str(out) if out.ndim == 0 else out


def describe(
    angle: ArrayLike, *, reference: str = "right-ccw", units: Units = "deg", decimals: int = 1
) -> str:
    """Plain words for one direction, as seen on screen.

    Examples
    --------
    >>> describe(28.07)
    'up and to the right, 28.1° above horizontal'
    >>> describe(33.69, reference="down-cw")
    'down and to the left, 56.3° below horizontal'
    >>> describe(float("nan"))
    'no motion (direction undefined)'
    """
    if np.ndim(angle) != 0:
        raise FlowdirError("describe() takes a single direction; loop over arrays")
    a = float(angle)
    if not math.isfinite(a):
        return "no motion (direction undefined)"
    phi = float(_wrap(_screen_deg(a, _reference(reference), units), "signed"))
    elevation = round(abs(phi) if abs(phi) <= 90 else 180 - abs(phi), decimals)
    vertical = "up" if phi > 0 else "down"
    horizontal = "right" if abs(phi) < 90 else "left"
    if elevation == 0:
        return f"to the {horizontal}"
    if elevation == 90:
        return f"straight {vertical}"
    side = "above" if vertical == "up" else "below"
    return f"{vertical} and to the {horizontal}, {elevation:.{decimals}f}° {side} horizontal"
