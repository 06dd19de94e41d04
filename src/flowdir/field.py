"""FlowField: a dense per-pixel displacement field between two frames, and its statistics.

Holds :class:`FlowField`, :class:`FlowStats` (direction, coherence, speed, moving
share), :class:`Region`, the noise floor and the forward–backward test. Axes are
image axes: ``dx`` to the right, ``dy`` **down** on screen, in px per pair, from the
first frame to the second, so that ``frame0(x, y) ≈ frame1(x + dx, y + dy)``.
Every angle is computed by :mod:`flowdir.motion`; circular means by
:mod:`flowdir.circular`. The camera's (global) motion is :mod:`flowdir.camera`'s;
:class:`CameraMotion`, :func:`classify_camera` and :func:`camera_components` are
re-exported here.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from . import circular, motion
from .camera import CAMERA_STILL_PX, CameraMotion, _fit_camera, camera_components, classify_camera
from .motion import FlowdirError

__all__ = [
    "CAMERA_STILL_PX",
    "CameraMotion",
    "FlowField",
    "FlowStats",
    "Region",
    "camera_components",
    "classify_camera",
    "estimate_noise_floor",
    "forward_backward_mask",
    "grid_regions",
]

CameraModel = Literal["affine", "homography"]

#: Below this length (px) no flow method resolves motion; the automatic noise floor never
#: goes lower.
MIN_NOISE_FLOOR = 0.05


@dataclass
class FlowField:
    """Per-pixel displacement between two frames.

    Attributes
    ----------
    dx, dy : ndarray, float32, shape (H, W)
        Displacement in pixels; ``dy > 0`` is down on screen (image axes).
    dt : float or None
        Seconds between the two frames; None means speeds are per frame.
    valid : ndarray of bool, shape (H, W), or None
        Pixels whose flow is trusted (e.g. forward–backward consistent); None
        means all pixels.
    method : str
        Name of the estimator that made the field.
    params : dict
        The estimator's parameters.
    """

    dx: NDArray[np.float32]
    dy: NDArray[np.float32]
    dt: float | None = None
    valid: NDArray[np.bool_] | None = None
    method: str = ""
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.dx = np.ascontiguousarray(self.dx, dtype=np.float32)
        self.dy = np.ascontiguousarray(self.dy, dtype=np.float32)
        if self.dx.ndim != 2 or self.dx.shape != self.dy.shape:
            raise FlowdirError(
                f"dx and dy must be 2-D arrays of one shape; got {self.dx.shape}, {self.dy.shape}"
            )
        if self.valid is not None:
            self.valid = np.asarray(self.valid, dtype=bool)
            if self.valid.shape != self.dx.shape:
                raise FlowdirError(
                    f"valid must have the flow's shape {self.dx.shape}; got {self.valid.shape}"
                )
        if self.dt is not None:
            self.dt = float(motion.resolve_dt(dt=self.dt))

    @classmethod
    def from_array(cls, flow: NDArray, **kwargs: Any) -> FlowField:
        """From an (H, W, 2) array of (dx, dy), as OpenCV returns it."""
        flow = np.asarray(flow)
        if flow.ndim != 3 or flow.shape[2] != 2:
            raise FlowdirError(f"flow must have shape (H, W, 2); got {flow.shape}")
        if flow.dtype == np.float32 and flow.flags.c_contiguous and flow.size:
            # OpenCV's split reads the interleaved array once (numpy's strided copies
            # read it twice): 25% less time, the same planes, contiguous, one buffer
            planes = np.empty((2, *flow.shape[:2]), np.float32)
            dx, dy = cv2.split(flow, [planes[0], planes[1]])
            return cls(dx, dy, **kwargs)
        return cls(flow[..., 0], flow[..., 1], **kwargs)

    def to_array(self) -> NDArray[np.float32]:
        """The (H, W, 2) float32 array of (dx, dy)."""
        return np.dstack([self.dx, self.dy])

    @property
    def shape(self) -> tuple[int, int]:
        return self.dx.shape  # type: ignore[return-value]

    @property
    def mask(self) -> NDArray[np.bool_]:
        """The valid mask, all True when none was set."""
        return np.ones(self.shape, bool) if self.valid is None else self.valid

    def motion(
        self,
        *,
        reference: str = "right-ccw",
        y_axis: motion.YAxis = "down",
        angle_range: motion.AngleRange = "signed",
        units: motion.Units = "deg",
        noise_floor: float = 0.0,
    ) -> motion.Motion:
        """Per-pixel velocity, speed and direction (see :func:`flowdir.motion.compute`).

        The field is in image axes; ``y_axis="up"`` only expresses ``vy`` with y
        pointing up. Directions are on-screen directions and do not change with it.
        """
        return motion.compute(
            self.dx,
            motion.from_image_y(self.dy, y_axis),
            dt=self.dt,
            reference=reference,
            y_axis=y_axis,
            angle_range=angle_range,
            units=units,
            noise_floor=noise_floor,
        )

    def _selection(
        self, region: Region | None, use_valid: bool, sample: int = 1
    ) -> tuple[NDArray[np.bool_] | None, int]:
        """Pixels to use on the ``sample`` grid (None: all) and how many the region holds."""
        k = sample
        if region is None:
            sel = None
            n_region = self.dx[::k, ::k].size
        else:
            sel = _region_mask(region, self.shape)[::k, ::k]
            n_region = int(sel.sum())
        if use_valid and self.valid is not None:
            valid = self.valid[::k, ::k]
            sel = valid if sel is None else sel & valid
        return sel, n_region

    def noise_floor(self, region: Region | None = None, use_valid: bool = True) -> float:
        """The automatic noise floor (px), see :func:`estimate_noise_floor`."""
        return estimate_noise_floor(self, self._selection(region, use_valid)[0])

    def statistics(
        self,
        *,
        reference: str = "right-ccw",
        units: motion.Units = "deg",
        region: Region | None = None,
        noise_floor: float | None = None,
        use_valid: bool = True,
        camera: CameraModel | CameraMotion | None = None,
        sample: int = 1,
        moving: NDArray[np.bool_] | None = None,
        moving_step: int = 1,
        min_area: float = 0.0,
    ) -> FlowStats:
        """Dominant direction, coherence, speed and moving fraction of the field.

        Parameters
        ----------
        reference, units
            How to express directions (see :mod:`flowdir.motion`).
        region : Region, optional
            Only pixels inside it.
        noise_floor : float, optional
            Pixels whose displacement is at most this long (px) count as still;
            by default chosen from the field (:func:`estimate_noise_floor`).
        use_valid : bool
            Only trusted pixels (``valid``), the default.
        camera : {"affine", "homography"}, optional
            Also fit the global (camera) motion with RANSAC and report the
            residual object motion apart from it (``.camera``, ``.objects``).
        sample : int
            Use every ``sample``-th pixel in each direction: medians and means of
            tens of thousands of pixels are as good as of millions, and cheaper.
        moving : (h, w) bool, optional
            Which pixels move (e.g. :attr:`flowdir.moving.MotionEvidence.mask`, on a
            grid of step ``moving_step``: cell (i, j) is pixel (step·j, step·i)),
            instead of "longer than the noise floor".
        moving_step : int
            Grid step of ``moving`` (px of the field).
        min_area : float
            Least moving area (px² of the field) for anything to move: below it the
            statistics are :meth:`FlowStats.still`'s.
        camera : {"affine", "homography"} or CameraMotion, optional
            A fitted :class:`CameraMotion` (e.g. :func:`flowdir.moving.scene_motion`'s)
            is used as it is, without fitting again.

        Returns
        -------
        FlowStats
            Its ``dominant_direction`` is the main direction mode's mean when the
            moving pixels' directions are multi-modal (:func:`flowdir.circular.modes`),
            with ``direction_share`` and ``direction2``/``direction2_share``.
        """
        return _Sampled(self, sample, moving, moving_step, use_valid).statistics(
            reference=reference,
            units=units,
            region=region,
            noise_floor=noise_floor,
            camera=camera,
            min_area=min_area,
        )

    def grid_statistics(
        self, rows: int, cols: int, **kwargs: Any
    ) -> list[tuple[Region, FlowStats]]:
        """:meth:`statistics` for each cell of a ``rows × cols`` grid, row by row."""
        return [
            (r, self.statistics(region=r, **kwargs)) for r in grid_regions(self.shape, rows, cols)
        ]

    def histogram(
        self,
        *,
        bins: int = 16,
        weights: circular.Weights = "magnitude",
        reference: str = "right-ccw",
        units: motion.Units = "deg",
        region: Region | None = None,
        noise_floor: float | None = None,
        use_valid: bool = True,
    ) -> circular.Histogram:
        """Direction histogram of the moving pixels (see :func:`flowdir.circular.histogram`)."""
        sel, _ = self._selection(region, use_valid)
        floor = estimate_noise_floor(self, sel) if noise_floor is None else noise_floor
        return circular.histogram(
            self.dx if sel is None else self.dx[sel],
            self.dy if sel is None else self.dy[sel],
            bins=bins,
            weights=weights,
            noise_floor=floor,
            reference=reference,
            units=units,
        )

    def compensate(self, camera: CameraMotion) -> FlowField:
        """The residual (object) motion after removing the global motion ``camera``."""
        cx, cy = camera.flow(self.shape)
        return FlowField(
            self.dx - cx,
            self.dy - cy,
            dt=self.dt,
            valid=self.valid,
            method=self.method,
            params={**self.params, "compensated": camera.model},
        )


def forward_backward_mask(
    forward: FlowField, backward: FlowField, *, alpha: float = 0.01, beta: float = 0.5
) -> NDArray[np.bool_]:
    """Pixels whose forward flow is undone by the backward flow (occlusion test).

    A pixel is consistent when ``|w(x) + ŵ(x + w(x))|² < alpha (|w|² + |ŵ|²) + beta``
    with ``w`` the forward and ``ŵ`` the backward flow sampled where ``w`` lands,
    the criterion of Sundaram, Brox and Keutzer (2010). Pixels whose flow leaves
    the frame are inconsistent.

    References
    ----------
    N. Sundaram, T. Brox, K. Keutzer, "Dense point trajectories by GPU-accelerated
    large displacement optical flow", ECCV 2010.
    """
    import cv2

    if forward.shape != backward.shape:
        raise FlowdirError(
            f"forward and backward flows differ in shape: {forward.shape} vs {backward.shape}"
        )
    h, w = forward.shape
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    mx, my = gx + forward.dx, gy + forward.dy
    bdx = cv2.remap(backward.dx, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    bdy = cv2.remap(backward.dy, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    err = (forward.dx + bdx) ** 2 + (forward.dy + bdy) ** 2
    bound = alpha * (forward.dx**2 + forward.dy**2 + bdx**2 + bdy**2) + beta
    inside = (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)
    return (err < bound) & inside


class _Sampled:
    """A field read once on its ``sample`` grid, for the statistics of the frame and of
    any number of regions (:meth:`FlowField.statistics` is one of these per call).

    The grid's dx, dy (and valid, moving) are contiguous copies of every ``sample``-th
    pixel, made once: each scope's statistics then gather from small dense arrays.

    ``moving`` (on a ``moving_step`` grid) is what moves on screen; ``relative``, what
    moves against a moving camera's motion (the video's evidence, judged on the frames
    against the camera null): the objects' statistics then read those cells alone,
    not every cell whose flow departs from the fitted model by the flow's noise floor
    (a fit's own error on a pan is above that floor on most of the frame).
    """

    def __init__(
        self,
        flow: FlowField,
        sample: int = 1,
        moving: NDArray[np.bool_] | None = None,
        moving_step: int = 1,
        use_valid: bool = True,
        relative: NDArray[np.bool_] | None = None,
    ) -> None:
        k = int(sample)
        if k < 1:
            raise FlowdirError(f"sample must be a whole number ≥ 1; got {sample!r}")
        self.flow, self.k = flow, k
        if k == 1:
            self.dx, self.dy = flow.dx, flow.dy
        else:
            self.dx = np.ascontiguousarray(flow.dx[::k, ::k])
            self.dy = np.ascontiguousarray(flow.dy[::k, ::k])
        valid = flow.valid if use_valid else None
        self.valid = None if valid is None else np.ascontiguousarray(valid[::k, ::k])
        self.moving = None if moving is None else _moving_on(moving, moving_step, flow.shape, k)
        self.relative = (
            self.moving if relative is None else _moving_on(relative, moving_step, flow.shape, k)
        )

    def _selection(self, region: Region | None) -> tuple[NDArray[np.bool_] | None, int]:
        """As :meth:`FlowField._selection`, on this grid."""
        if region is None:
            sel, n_region = None, self.dx.size
        else:
            sel = _region_mask(region, self.flow.shape)[:: self.k, :: self.k]
            n_region = int(np.count_nonzero(sel))
        if self.valid is not None:
            sel = self.valid if sel is None else sel & self.valid
        return sel, n_region

    def statistics(
        self,
        *,
        reference: str = "right-ccw",
        units: motion.Units = "deg",
        region: Region | None = None,
        noise_floor: float | None = None,
        camera: CameraModel | CameraMotion | None = None,
        min_area: float = 0.0,
    ) -> FlowStats:
        """:meth:`FlowField.statistics` of this grid (its parameters)."""
        dx, dy, k, mov, dt = self.dx, self.dy, self.k, self.moving, self.flow.dt
        sel, n_region = self._selection(region)
        floor = (
            _noise_floor(dx, dy, sel) if noise_floor is None else motion._check_floor(noise_floor)
        )
        out = _stats(dx, dy, sel, n_region, floor, dt, reference, units, mov, k)
        if out.moving_area < min_area:
            out = out.still()
        if camera is None:
            return out
        if isinstance(camera, CameraMotion):
            cam = camera
        else:
            model = motion._choice("camera", camera, ("affine", "homography"))
            cam = _fit_camera(
                dx, dy, sel, model, max(floor, 0.1), reference, units, dt, k, self.flow.shape
            )
        if cam is None:
            return dataclasses.replace(out, camera=None, objects=None)
        rel = self.relative
        if rel is not None and not rel.any():
            ox, oy = dx, dy  # nothing moves: the camera's flow is never read
        else:
            cx, cy = cam.flow(dx.shape, step=k)
            ox, oy = dx - cx, dy - cy
        objects = _stats(ox, oy, sel, n_region, floor, dt, reference, units, rel, k)
        if objects.moving_area < min_area:
            objects = objects.still()
        return dataclasses.replace(out, camera=cam, objects=objects)


# --- regions ------------------------------------------------------------------------


@dataclass(frozen=True)
class Region:
    """A region of interest in pixel coordinates (x right, y down, origin top-left).

    Either a rectangle ``(x, y, w, h)`` or a polygon of (x, y) vertices.
    """

    name: str = ""
    rect: tuple[int, int, int, int] | None = None
    polygon: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self) -> None:
        if (self.rect is None) == (self.polygon is None):
            raise FlowdirError("a region is either a rectangle (x, y, w, h) or a polygon")
        if self.rect is not None:
            if self.rect[2] <= 0 or self.rect[3] <= 0:
                raise FlowdirError(f"region {self.label}: width and height must be > 0")
        if self.polygon is not None and len(self.polygon) < 3:
            raise FlowdirError(f"region {self.label}: a polygon needs at least 3 vertices")

    @property
    def label(self) -> str:
        if self.name:
            return self.name
        if self.rect is not None:
            return "rect " + ",".join(str(v) for v in self.rect)
        return f"polygon of {len(self.polygon or ())} vertices"

    @classmethod
    def parse(cls, text: str, name: str = "") -> Region:
        """``"x,y,w,h"`` (a rectangle) or ``"x1,y1 x2,y2 x3,y3 …"`` (a polygon).

        An optional ``"name="`` prefix names the region.
        """
        raw = text.strip()
        if "=" in raw:
            name, raw = (p.strip() for p in raw.split("=", 1))
        poly = rect = None
        try:
            if " " in raw or ";" in raw:
                pts = [p for p in raw.replace(";", " ").split() if p]
                poly = tuple(tuple(float(v) for v in p.split(",")) for p in pts)
                if any(len(p) != 2 for p in poly):
                    raise ValueError
            else:
                rect = tuple(round(float(v)) for v in raw.split(","))
                if len(rect) != 4:
                    raise ValueError
        except ValueError:
            raise FlowdirError(
                f"region {text!r}: expected x,y,w,h (a rectangle) or 'x1,y1 x2,y2 x3,y3' "
                "(a polygon), in pixels"
            ) from None
        return cls(name=name, rect=rect, polygon=poly)  # type: ignore[arg-type]

    def mask(self, shape: tuple[int, int]) -> NDArray[np.bool_]:
        """Boolean mask of the region's pixels in a frame of ``shape`` (H, W)."""
        h, w = shape
        out = np.zeros((h, w), np.uint8)
        if self.rect is not None:
            x, y, rw, rh = self.rect
            out[max(y, 0) : max(y + rh, 0), max(x, 0) : max(x + rw, 0)] = 1
        else:
            pts = np.round(np.asarray(self.polygon, np.float64)).astype(np.int32)
            cv2.fillPoly(out, [pts], 1)
        if not out.any():
            raise FlowdirError(f"region {self.label} lies outside the {w}×{h} frame")
        return out.astype(bool)

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if v not in (None, "")}


def grid_regions(shape: tuple[int, int], rows: int, cols: int) -> list[Region]:
    """``rows × cols`` rectangles tiling a frame of ``shape`` (H, W), row by row."""
    if rows < 1 or cols < 1:
        raise FlowdirError(f"grid must be at least 1×1 cells; got {rows}×{cols}")
    h, w = shape
    ys = np.linspace(0, h, rows + 1).round().astype(int)
    xs = np.linspace(0, w, cols + 1).round().astype(int)
    if rows > h or cols > w:
        raise FlowdirError(f"grid {rows}×{cols} has more cells than the {w}×{h} frame has pixels")
    return [
        Region(
            name=f"r{r}c{c}",
            rect=(int(xs[c]), int(ys[r]), int(xs[c + 1] - xs[c]), int(ys[r + 1] - ys[r])),
        )
        for r in range(rows)
        for c in range(cols)
    ]


# --- statistics ----------------------------------------------------------------------


@dataclass(frozen=True)
class FlowStats:
    """Direction and speed statistics of a flow field (or of a region of it).

    Attributes
    ----------
    dominant_direction : float
        Magnitude-weighted circular mean direction of the moving pixels, under
        ``reference`` in ``units``; NaN when nothing moves.
    coherence : float
        Mean resultant length in [0, 1] of the moving pixels' directions
        (magnitude-weighted): 1 = all move one way.
    spread : float
        Circular standard deviation of the directions, in ``units``.
    speed_median, speed_mean, speed_p10, speed_p90 : float
        Speed of the moving pixels (0 when nothing moves), in ``speed_unit``.
    mean_dx, mean_dy : float
        Mean displacement of the moving pixels, px per pair, image axes (dy down);
        0 when nothing moves.
    moving_fraction : float
        Share of the considered pixels that move (|d| > ``noise_floor``).
    valid_fraction : float
        Share of the region's pixels that were trusted (the field's ``valid``).
    noise_floor : float
        Displacement (px) at or below which a pixel counts as still.
    pixels : int
        Pixels considered (in the region and valid).
    camera : CameraMotion or None
        The global motion, when asked for.
    objects : FlowStats or None
        Statistics of the residual motion after removing ``camera``.
    moving_area : float
        Moving area, px² of the analysed field (moving pixels × sample²).
    direction_share : float
        Share of the moving weight (magnitude) in the main direction mode: 1 when
        unimodal, NaN when nothing moves.
    direction2, direction2_share : float
        The second direction mode and its share (NaN and 0 when unimodal).
    """

    dominant_direction: float
    coherence: float
    spread: float
    speed_median: float
    speed_mean: float
    speed_p10: float
    speed_p90: float
    speed_unit: str
    mean_dx: float
    mean_dy: float
    moving_fraction: float
    valid_fraction: float
    noise_floor: float
    pixels: int
    reference: str
    units: str
    camera: CameraMotion | None = None
    objects: FlowStats | None = None
    moving_area: float = 0.0
    direction_share: float = math.nan
    direction2: float = math.nan
    direction2_share: float = 0.0

    @property
    def moving(self) -> bool:
        return math.isfinite(self.dominant_direction)

    def still(self) -> FlowStats:
        """The "nothing moves" version of these statistics (a still pair): no
        direction (NaN), speeds and moving area 0; the pixel counts, noise floor,
        camera and units are kept."""
        nan = math.nan
        return FlowStats(
            **{
                **self.__dict__,
                "dominant_direction": nan,
                "coherence": nan,
                "spread": nan,
                "speed_median": 0.0,
                "speed_mean": 0.0,
                "speed_p10": 0.0,
                "speed_p90": 0.0,
                "mean_dx": 0.0,
                "mean_dy": 0.0,
                "moving_fraction": 0.0,
                "objects": None if self.objects is None else self.objects.still(),
                "moving_area": 0.0,
                "direction_share": nan,
                "direction2": nan,
                "direction2_share": 0.0,
            }
        )

    @property
    def description(self) -> str:
        return motion.describe(self.dominant_direction, reference=self.reference, units=self.units)

    @property
    def compass(self) -> str:
        return motion.compass(self.dominant_direction, reference=self.reference, units=self.units)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: undefined numbers become None."""

        def num(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        deg = motion.to_degrees(self.dominant_direction, self.units)
        return {
            "dominant_direction_deg": num(float(deg)),
            "description": self.description,
            "compass": self.compass,
            "coherence": num(self.coherence),
            "spread_deg": num(float(motion.to_degrees(self.spread, self.units))),
            "speed": num(self.speed_median),
            "speed_mean": num(self.speed_mean),
            "speed_p10": num(self.speed_p10),
            "speed_p90": num(self.speed_p90),
            "speed_unit": self.speed_unit,
            "mean_dx_px": self.mean_dx,
            "mean_dy_px": self.mean_dy,
            "moving_fraction": num(self.moving_fraction),
            "valid_fraction": num(self.valid_fraction),
            "noise_floor_px": self.noise_floor,
            "pixels": self.pixels,
            "reference": self.reference,
            "camera": None if self.camera is None else self.camera.to_dict(),
            "objects": None if self.objects is None else self.objects.to_dict(),
            "moving_area_px2": self.moving_area,
            "direction_share": num(self.direction_share),
            "direction2_deg": num(float(motion.to_degrees(self.direction2, self.units))),
            "direction2_share": self.direction2_share,
        }


def estimate_noise_floor(flow: FlowField, mask: NDArray[np.bool_] | None = None) -> float:
    """A displacement length (px) below which flow is indistinguishable from noise.

    The noise σ is estimated robustly from what a 3×3 median filter removes from
    the flow (motion is piecewise smooth, estimation noise is not). For white
    Gaussian noise of σ per component the median residual length is 1.0905 σ
    (measured by simulation: ``tests/test_field.py`` checks it). The floor is 4σ
    (a still pixel exceeds it with probability e⁻⁸ ≈ 0.03 %), never below
    ``MIN_NOISE_FLOOR``.
    """
    return _noise_floor(flow.dx, flow.dy, mask)


def _noise_floor(dx: NDArray, dy: NDArray, mask: NDArray[np.bool_] | None) -> float:
    dx, dy = np.ascontiguousarray(dx), np.ascontiguousarray(dy)
    rx = dx - cv2.medianBlur(dx, 3)
    ry = dy - cv2.medianBlur(dy, 3)
    r2 = rx[::2, ::2] ** 2 + ry[::2, ::2] ** 2  # every 4th pixel is plenty for a median
    if mask is not None:
        r2 = r2[mask[::2, ::2]]
    if r2.size == 0:
        return MIN_NOISE_FLOOR
    sigma = math.sqrt(_median(r2.ravel())) / _MEDIAN_RESIDUAL_PER_SIGMA
    return max(4.0 * sigma, MIN_NOISE_FLOOR)


_MEDIAN_RESIDUAL_PER_SIGMA = 1.0905


# np.median and np.percentile select with np.partition, which for two or more ranks is
# 6× slower than sorting the whole sample (numpy sorts float32 with SIMD): the same order
# statistics, combined as numpy combines them, give the same numbers.


def _median(a: NDArray) -> float:
    """``float(np.median(a))`` of a non-empty 1-D array, by one sort."""
    s = np.sort(a)
    if np.isnan(s[-1]):
        return math.nan
    h = s.size // 2
    return float(np.mean(s[h - 1 : h + 1] if s.size % 2 == 0 else s[h : h + 1]))


_QUANTILES = np.array([0.1, 0.5, 0.9])


def _percentiles(a: NDArray) -> tuple[float, float, float]:
    """``np.percentile(a, [10, 50, 90])`` (linear method) of a non-empty 1-D array."""
    s = np.sort(a)
    if np.isnan(s[-1]):
        return math.nan, math.nan, math.nan
    v = (s.size - 1) * _QUANTILES
    lo = v.astype(np.intp)  # ⌊v⌋, v ≥ 0
    g = v - lo
    lo_v, hi_v = s[lo], s[np.minimum(lo + 1, s.size - 1)]
    d = hi_v - lo_v
    # numpy's lerp: from the nearer end, so that the ends are exact
    r = np.where(g >= 0.5, hi_v - d * (1 - g), lo_v + d * g)
    return float(r[0]), float(r[1]), float(r[2])


@functools.lru_cache(maxsize=64)
def _region_mask(region: Region, shape: tuple[int, int]) -> NDArray[np.bool_]:
    m = region.mask(shape)
    m.flags.writeable = False
    return m


def _stats(
    dx: NDArray[np.float32],
    dy: NDArray[np.float32],
    sel: NDArray[np.bool_] | None,
    n_region: int,
    floor: float,
    dt: float | None,
    reference: str,
    units: str,
    moving: NDArray[np.bool_] | None = None,
    sample: int = 1,
) -> FlowStats:
    # the magnitude-weighted mean direction is that of the summed displacement, so
    # the per-pixel work is one hypot, one comparison and a few sums
    if moving is None:
        x, y = (dx.ravel(), dy.ravel()) if sel is None else (dx[sel], dy[sel])
        n_px = int(x.size)
        length = np.hypot(x, y)
        mov = length > floor
        lm, xm, ym = length[mov], x[mov], y[mov]
    else:
        # only the moving pixels are read: a still pair (nothing moves) costs nothing
        m = moving if sel is None else moving & sel
        n_px = int(dx.size if sel is None else np.count_nonzero(sel))
        xm, ym = dx[m], dy[m]
        lm = np.hypot(xm, ym)
        nz = lm > 0
        if not nz.all():
            lm, xm, ym = lm[nz], xm[nz], ym[nz]
    sx = float(xm.sum(dtype=np.float64))
    sy = float(ym.sum(dtype=np.float64))
    total = float(lm.sum(dtype=np.float64))
    mean = circular.from_sums(sx, sy, total, int(lm.size), reference=reference, units=units)
    if lm.size:
        p10, p50, p90 = _percentiles(lm)
        smean = total / lm.size
        if dt is not None:
            p10, p50, p90, smean = p10 / dt, p50 / dt, p90 / dt, smean / dt
    else:
        p10 = p50 = p90 = smean = 0.0
    direction, share1, d2, share2 = mean.direction, (1.0 if lm.size else math.nan), math.nan, 0.0
    if lm.size >= 8 and mean.coherence < 0.9:  # a tight single stream needs no modes
        every = max(1, lm.size // 4000)
        ang = motion.direction(xm[::every], ym[::every], reference=reference, units=units)
        ms = circular.modes(ang, weights=lm[::every], reference=reference, units=units)
        if len(ms) >= 2:
            direction, share1 = ms[0].direction, ms[0].share
            d2, share2 = ms[1].direction, ms[1].share
    return FlowStats(
        dominant_direction=direction,
        coherence=mean.coherence if lm.size else math.nan,
        spread=mean.spread if lm.size else math.nan,
        speed_median=p50,
        speed_mean=smean,
        speed_p10=p10,
        speed_p90=p90,
        speed_unit="px/frame" if dt is None else "px/s",
        mean_dx=sx / lm.size if lm.size else 0.0,
        mean_dy=sy / lm.size if lm.size else 0.0,
        moving_fraction=float(lm.size / n_px) if n_px else 0.0,
        valid_fraction=n_px / n_region if n_region else 0.0,
        noise_floor=floor,
        pixels=n_px,
        reference=motion._reference(reference).name,
        units=units,
        moving_area=float(lm.size * sample * sample),
        direction_share=share1,
        direction2=d2,
        direction2_share=share2,
    )


def _moving_on(
    moving: NDArray[np.bool_], step: int, shape: tuple[int, int], sample: int
) -> NDArray[np.bool_]:
    """A moving mask on a ``step`` grid, read at every ``sample``-th pixel of ``shape``."""
    m = np.asarray(moving, bool)
    if m.ndim != 2 or step < 1:
        raise FlowdirError(f"moving must be a 2-D mask on a grid of step ≥ 1; got {m.shape}")
    h, w = shape
    nh, nw = len(range(0, h, sample)), len(range(0, w, sample))
    if step == sample and m.shape == (nh, nw):
        return m
    if sample % step == 0:  # rows (i·sample) // step = i·r: a strided view, no gather
        r = sample // step
        sub = m[::r, ::r]
        if sub.shape[0] >= nh and sub.shape[1] >= nw:
            return np.ascontiguousarray(sub[:nh, :nw])
    rows = np.minimum(np.arange(0, h, sample) // step, m.shape[0] - 1)
    cols = np.minimum(np.arange(0, w, sample) // step, m.shape[1] - 1)
    return m[np.ix_(rows, cols)]
