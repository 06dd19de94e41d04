"""FlowField: a dense per-pixel displacement field between two frames.

Axes are image axes: ``dx`` to the right, ``dy`` **down** on screen, in pixels,
from the first frame to the second, so that ``frame0(x, y) ≈ frame1(x + dx, y + dy)``.
Every angle is computed by :mod:`flowdir.motion`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import motion
from .motion import FlowdirError

__all__ = ["FlowField", "forward_backward_mask"]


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
        self.dx = np.asarray(self.dx, dtype=np.float32)
        self.dy = np.asarray(self.dy, dtype=np.float32)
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
        y_axis = motion._choice("y_axis", y_axis, motion.Y_AXES)
        dy = self.dy if y_axis == "down" else -self.dy
        return motion.compute(
            self.dx,
            dy,
            dt=self.dt,
            reference=reference,
            y_axis=y_axis,
            angle_range=angle_range,
            units=units,
            noise_floor=noise_floor,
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
