"""Optical-flow estimators behind one registry, three presets and :func:`estimate`.

Every method maps two frames to a :class:`~flowdir.field.FlowField` of per-pixel
(dx, dy) in pixels, dx to the right and dy **down** on screen, from ``frame0`` to
``frame1`` (``frame0(x, y) ≈ frame1(x + dx, y + dy)``).

>>> from flowdir.estimators import method_names
>>> {"fast", "balanced", "accurate", "dis-fast", "horn-schunck"} <= set(method_names())
True
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import motion
from ..field import FlowField, forward_backward_mask
from ..motion import FlowdirError
from . import horn_schunck as _hs
from . import lucas_kanade as _lk
from . import opencv as _cv
from . import presets as _presets
from ._frames import MIN_SIDE, prepare_pair
from ._measured import MEASURED, MEASURED_COMMAND, MEASURED_NOTE, MEASURED_REACH
from .lucas_kanade import Tracks, track_features

__all__ = [
    "PRESETS",
    "Bound",
    "Measured",
    "Method",
    "Tracks",
    "estimate",
    "get_method",
    "measured",
    "method_names",
    "methods",
    "register",
    "track_features",
]


@dataclass(frozen=True)
class Measured:
    """Accuracy and speed measured on the 8 Middlebury training pairs (gray 10→11).

    ``epe`` and ``ae`` are means over sequences of the mean endpoint error (px) and
    angular error (°) over known pixels; ``ms`` the median time per pair on the
    2-core development machine; ``reach`` the largest whole-frame shift (px) of a
    640×480 texture it finds with a mean endpoint error below 0.5 px (None where not
    measured); ``command`` reproduces the numbers.
    """

    epe: float
    ae: float
    ms: float
    reach: float | None = None
    command: str = MEASURED_COMMAND
    note: str = MEASURED_NOTE


@dataclass(frozen=True)
class Bound:
    """The allowed values of one numeric method parameter.

    ``low``/``high`` are the limits (None: none on that side; ``high`` may also name
    another parameter of the method, checked when that one is given in the same call),
    ``low_open``/``high_open`` exclude the limit itself, and ``values`` (when set) is the
    whole list of allowed values instead. Every numeric parameter of every registered
    method has one, so no request can make one pair take minutes or exhaust memory.
    """

    low: float | None = None
    high: float | str | None = None
    low_open: bool = False
    high_open: bool = False
    values: tuple[float, ...] | None = None

    def __str__(self) -> str:
        if self.values is not None:
            return "one of " + ", ".join(str(v) for v in self.values)
        lo, hi = self.low, self.high
        if lo is not None and hi is not None:
            if not (self.low_open or self.high_open) and _whole(lo) and _whole(hi):
                return f"in {lo}..{hi}"
            left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
            return f"in {left}{lo}, {hi}{right}"
        if lo is not None:
            return f"{'>' if self.low_open else '≥'} {lo}"
        if hi is not None:
            return f"{'<' if self.high_open else '≤'} {hi}"
        return "any value"

    def violation(self, value: float, given: Mapping[str, Any]) -> str | None:
        """Why ``value`` is not allowed (None if it is); ``given``: the call's other params."""
        if self.values is not None:
            return None if value in self.values else f"must be {self}"
        lo, hi = self.low, self.high
        if isinstance(hi, str):
            if hi not in given:
                hi = None
            else:
                ref = given[hi]
                if lo is not None and not (value > lo if self.low_open else value >= lo):
                    return f"must be {Bound(lo, low_open=self.low_open)}"
                if not (value < ref if self.high_open else value <= ref):
                    return f"must be {'<' if self.high_open else '≤'} {self.high} ({ref})"
                return None
        bad_lo = lo is not None and not (value > lo if self.low_open else value >= lo)
        bad_hi = hi is not None and not (value < hi if self.high_open else value <= hi)
        return f"must be {self}" if bad_lo or bad_hi else None


def _whole(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _in(low: float, high: float) -> Bound:
    """Closed range ``low..high``."""
    return Bound(low, high)


POSITIVE = Bound(0, low_open=True)
NON_NEGATIVE = Bound(0)
FRACTION = Bound(0, 1, low_open=True, high_open=True)


@dataclass(frozen=True)
class Method:
    """One registered estimator.

    Attributes
    ----------
    name : str
        Registry name, e.g. ``"dis-fast"``.
    summary : str
        What it is, in one line.
    family : str
        Where it comes from (``"OpenCV"``, ``"opencv-contrib"``, ``"flowdir"``, ``"preset"``).
    solver : callable
        ``solver(frame0, frame1, **params)`` on 8-bit frames returning an (H, W, 2)
        float32 flow, or ``(flow, valid)``.
    defaults : mapping
        Every parameter a user may set, with its default value.
    fixed : mapping
        Arguments always passed to the solver (not user-settable).
    choices : mapping
        Allowed values of string parameters.
    bounds : mapping
        The :class:`Bound` of every numeric (int or float, not bool) parameter,
        checked by :meth:`bind`.
    color : bool
        The solver wants BGR frames rather than gray.
    min_side : int
        Smallest frame side (px) the solver handles.
    """

    name: str
    summary: str
    family: str
    solver: Callable[..., Any]
    defaults: Mapping[str, Any] = field(default_factory=dict)
    fixed: Mapping[str, Any] = field(default_factory=dict)
    choices: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    bounds: Mapping[str, Bound] = field(default_factory=dict)
    color: bool = False
    min_side: int = MIN_SIDE

    def bind(self, params: Mapping[str, Any]) -> dict[str, Any]:
        """The full parameter set for ``params`` (checked), defaults filled in."""
        unknown = [k for k in params if k not in self.defaults]
        if unknown:
            allowed = ", ".join(self.defaults) if self.defaults else "none"
            raise FlowdirError(
                f"method {self.name!r} has no parameter {unknown[0]!r}; allowed: {allowed}"
            )
        out = dict(self.defaults)
        for k, v in params.items():
            out[k] = _check_param(self, k, v, self.defaults[k])
        given = {k: out[k] for k in params}
        for k in params:
            b = self.bounds.get(k)
            why = None if b is None else b.violation(out[k], given)
            if why is not None:
                raise FlowdirError(f"{self.name}: params.{k} {why}; got {params[k]!r}")
        return out


def _check_param(m: Method, name: str, value: Any, default: Any) -> Any:
    where = f"{m.name}: params.{name}"
    if isinstance(default, bool):
        if not isinstance(value, bool | np.bool_):
            raise FlowdirError(f"{where} must be true or false; got {value!r}")
        return bool(value)
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise FlowdirError(f"{where} must be an integer; got {value!r}")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not np.isfinite(value):
            raise FlowdirError(f"{where} must be a finite number; got {value!r}")
        return float(value)
    if isinstance(default, str):
        allowed = m.choices.get(name)
        if not isinstance(value, str) or (allowed and value not in allowed):
            raise FlowdirError(
                f"{where}={value!r} is not allowed; choose one of: {', '.join(allowed or ())}"
            )
        return value
    if isinstance(default, tuple):
        if not isinstance(value, tuple | list) or len(value) != len(default):
            raise FlowdirError(
                f"{where} must be a sequence of {len(default)} values; got {value!r}"
            )
        return tuple(_check_param(m, name, v, d) for v, d in zip(value, default, strict=True))
    return value


_REGISTRY: dict[str, Method] = {}


def register(method: Method) -> Method:
    """Add (or replace) a method in the registry."""
    _REGISTRY[method.name] = method
    return method


def method_names() -> list[str]:
    """Registered names: the presets first, then the methods."""
    return list(_REGISTRY)


def methods() -> list[Method]:
    """All registered methods, presets first."""
    return list(_REGISTRY.values())


def get_method(name: str) -> Method:
    """The method called ``name``; FlowdirError listing the names otherwise."""
    if not isinstance(name, str) or name not in _REGISTRY:
        raise FlowdirError(f"method={name!r} is not known; choose one of: {', '.join(_REGISTRY)}")
    return _REGISTRY[name]


def measured(name: str) -> Measured | None:
    """The stored Middlebury measurement of method ``name``, if there is one."""
    row = MEASURED.get(name)
    return None if row is None else Measured(*row, reach=MEASURED_REACH.get(name))


def _run(m: Method, a: np.ndarray, b: np.ndarray, kwargs: Mapping[str, Any]) -> tuple[Any, Any]:
    out = m.solver(a, b, **m.fixed, **kwargs)
    flow, valid = out if isinstance(out, tuple) else (out, None)
    return np.asarray(flow, np.float32), valid


def estimate(
    frame0: Any,
    frame1: Any,
    *,
    method: str = "balanced",
    dt: float | None = None,
    fps: float | None = None,
    consistency: bool = False,
    **params: Any,
) -> FlowField:
    """Optical flow from ``frame0`` to ``frame1``.

    Parameters
    ----------
    frame0, frame1 : ndarray or path
        Frames of one size: gray (H, W) or colour (H, W, 3|4) in OpenCV's BGR order,
        uint8, uint16 or float; or paths of image files. Non-uint8 frames are mapped
        to 0..255 by one affine map for both frames (their joint min and max).
    method : str
        A preset (``"fast"``, ``"balanced"``, ``"accurate"``) or a method name; see
        :func:`method_names` and ``flowdir methods``.
    dt, fps : float, optional
        Seconds between the frames, or the frame rate (not both). Without either the
        field's speeds are per frame.
    consistency : bool
        Also estimate the backward flow and mark pixels whose forward flow it does not
        undo as invalid (:func:`flowdir.field.forward_backward_mask`). Doubles the cost.
    **params
        The method's parameters (``flowdir methods --verbose`` lists them).

    Returns
    -------
    FlowField
        ``dx``, ``dy`` in px (dy down), ``dt`` in s or None, ``valid`` (None unless
        ``consistency`` or the method marks pixels), ``method``, ``params``.

    Raises
    ------
    FlowdirError
        Unknown method or parameter, a bad parameter value, bad dt/fps, or a frame
        that is unreadable, empty, of a bad shape or dtype, or of another size
        (the message names ``frame0``/``frame1``).

    Examples
    --------
    >>> import numpy as np
    >>> from flowdir import evaluate
    >>> a = evaluate.texture((128, 128), seed=3)
    >>> b = evaluate.fourier_shift(a, 2.0, 1.0)
    >>> f = estimate(a, b, method="fast", fps=25)
    >>> round(float(np.median(f.dx)), 1), round(float(np.median(f.dy)), 1), f.dt
    (2.0, 1.0, 0.04)
    """
    m = get_method(method)
    kwargs = m.bind(params)
    step = motion.resolve_dt(dt, fps)
    if np.ndim(step) != 0:
        raise FlowdirError("dt/fps must be a single number for a pair of frames")
    a, b = prepare_pair(frame0, frame1, color=m.color, min_side=m.min_side)
    flow, valid = _run(m, a, b, kwargs)
    if consistency:
        back, _ = _run(m, b, a, kwargs)
        fb = forward_backward_mask(FlowField.from_array(flow), FlowField.from_array(back))
        valid = fb if valid is None else valid & fb
    params_used = {**m.fixed, **kwargs}
    return FlowField.from_array(flow, dt=step, valid=valid, method=m.name, params=params_used)


# --- the registry ---------------------------------------------------------------------

for _name, _preset in _presets.PRESETS.items():
    register(Method(_name, _preset.summary, "preset", _preset.solver, fixed=_preset.config))

#: DIS (OpenCV's DISOpticalFlow): pyramid levels, patches and iterations.
_DIS_BOUNDS = {
    "finest_scale": _in(0, 6),
    "coarsest_scale": _in(-1, 10),  # -1: chosen from the frame size
    "patch_size": _in(4, 64),
    "patch_stride": Bound(1, "patch_size", high_open=True),  # vs the default: dis() checks
    "descent_iterations": _in(1, 100),
    "refine_iterations": _in(0, 50),
    "refine_alpha": POSITIVE,
    "refine_gamma": POSITIVE,
    "refine_delta": POSITIVE,
}

for _p, _what in (
    ("ultrafast", "fastest OpenCV preset"),
    ("fast", "OpenCV preset"),
    ("medium", "OpenCV preset"),
):
    register(
        Method(
            f"dis-{_p}",
            f"Dense Inverse Search, {_what}; every DIS knob tunable",
            "OpenCV",
            _cv.dis,
            defaults=_cv.dis_parameters(_p),
            fixed={"preset": _p},
            bounds=_DIS_BOUNDS,
        )
    )

register(
    Method(
        "farneback",
        "Farnebäck polynomial expansion (0.5, 3, 15, 3, 5, 1.2)",
        "OpenCV",
        _cv.farneback,
        defaults=dict(
            pyr_scale=0.5,
            levels=3,
            winsize=15,
            iterations=3,
            poly_n=5,
            poly_sigma=1.2,
            gaussian=False,
        ),
        bounds=dict(
            pyr_scale=FRACTION,
            levels=_in(1, 10),
            winsize=_in(3, 101),
            iterations=_in(1, 50),
            poly_n=Bound(values=(5, 7)),
            poly_sigma=Bound(0, 3, low_open=True),
        ),
    )
)
register(
    Method(
        "lucas-kanade",
        "pyramidal Lucas–Kanade on Shi–Tomasi corners, densified by EPIC interpolation",
        "OpenCV",
        _lk.lucas_kanade,
        defaults=dict(
            max_corners=2000,
            quality_level=0.01,
            min_distance=5.0,
            block_size=7,
            win_size=21,
            max_level=3,
            iterations=30,
            epsilon=0.01,
            fb_threshold=1.0,
            neighbours=128,
        ),
        bounds=dict(
            max_corners=_in(1, 100_000),
            quality_level=Bound(0, 1, low_open=True),
            min_distance=_in(0.0, 1000.0),
            block_size=_in(1, 31),
            win_size=_in(3, 101),
            max_level=_in(0, 8),
            iterations=_in(1, 100),
            epsilon=POSITIVE,
            fb_threshold=POSITIVE,
            neighbours=_in(1, 1024),
        ),
    )
)
register(
    Method(
        "tvl1",
        "Dual TV-L1 (Zach, Pock, Bischof 2007)",
        "opencv-contrib",
        _cv.tvl1,
        defaults=dict(
            tau=0.25,
            lambda_=0.15,
            theta=0.3,
            scales=5,
            warps=5,
            epsilon=0.01,
            inner_iterations=30,
            outer_iterations=10,
            scale_step=0.8,
            gamma=0.0,
            median_filtering=5,
        ),
        bounds=dict(
            tau=Bound(0, 0.25, low_open=True),  # the scheme diverges above 1/4
            lambda_=POSITIVE,
            theta=POSITIVE,
            scales=_in(1, 10),
            warps=_in(1, 20),
            epsilon=POSITIVE,
            inner_iterations=_in(1, 100),
            outer_iterations=_in(1, 100),
            scale_step=FRACTION,
            gamma=NON_NEGATIVE,  # 0: no illumination term
            median_filtering=Bound(values=(1, 3, 5)),  # OpenCV's float median: 3 or 5; 1 off
        ),
    )
)
register(
    Method(
        "deepflow",
        "DeepFlow's variational flow without DeepMatching (no tunable parameters)",
        "opencv-contrib",
        _cv.deepflow,
    )
)
register(
    Method(
        "pcaflow",
        "PCA-Flow: sparse matches fitted by a PCA flow basis (frames ≥ 64 px; no parameters)",
        "opencv-contrib",
        _cv.pcaflow,
        min_side=64,
    )
)
register(
    Method(
        "rlof",
        "dense Robust Local Optical Flow, EPIC-interpolated (colour frames)",
        "opencv-contrib",
        _cv.rlof,
        defaults=dict(
            grid_step=6,
            forward_backward_threshold=1.0,
            interpolation="epic",
            post_processing=True,
            variational_refinement=False,
        ),
        choices={"interpolation": ("epic", "geodesic", "ric")},
        bounds={"grid_step": _in(1, 64), "forward_backward_threshold": _in(0.0, 100.0)},
        color=True,
        min_side=48,
    )
)
register(
    Method(
        "horn-schunck",
        "Horn–Schunck, coarse to fine with warping (flowdir's own, numpy + OpenCV)",
        "flowdir",
        _hs.horn_schunck,
        defaults=_hs.DEFAULTS,
        bounds=dict(
            alpha=POSITIVE,
            iterations=_in(1, 1000),
            warps=_in(1, 20),
            # levels grow as 1/(1 - downscale²) in total pixels: 0.95 is already ~10×
            downscale=Bound(0, 0.95, low_open=True),
            min_size=Bound(8),
            median_size=Bound(values=(1, 3, 5)),
            presmooth=_in(0.0, 10.0),
            finest_level=_in(0, 8),
        ),
    )
)

#: The preset names, fastest first.
PRESETS = tuple(_presets.PRESETS)
