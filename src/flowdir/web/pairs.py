"""Two frames → the JSON answer and pictures that ``flowdir pair`` gives, for the web.

Used by ``POST /api/v1/flow`` and by video jobs (for the pictures of one pair).
The numbers come from :func:`flowdir.estimators.estimate`,
:meth:`flowdir.field.FlowField.statistics` and ``histogram``; the pictures from
:mod:`flowdir.viz`.
"""

from __future__ import annotations

import base64
import io
import threading
from typing import Any

import cv2
import numpy as np

from .. import motion

__all__ = ["PICTURES", "analyse_pair", "data_url", "pictures", "png"]

#: The pictures of a pair, by name: colour-coded flow with its legend, arrows, rose.
PICTURES = ("color", "arrows", "rose")

# pyplot keeps global state: one figure at a time across the server's threads.
_PYPLOT = threading.Lock()


def analyse_pair(
    frame0: Any,
    frame1: Any,
    *,
    method: str,
    dt: float | None = None,
    fps: float | None = None,
    reference: str = "right-ccw",
    y_axis: str = "down",
    region: Any = None,
    camera: str | None = "affine",
    noise_floor: float | None = None,
    consistency: bool = True,
    bins: int = 16,
    expect: Any = None,
    params: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], Any, Any, Any]:
    """Flow, statistics and direction histogram of a pair (as ``flowdir pair --json``).

    Returns the JSON-ready answer, the FlowField, the FlowStats and the Histogram.
    ``expect`` (an :class:`~flowdir.video.Expectation`) adds how far the dominant
    direction is from the expected one; ``params`` go to the method.
    """
    from ..pair import analyze_pair

    result = analyze_pair(
        frame0,
        frame1,
        method=method,
        dt=dt,
        fps=fps,
        reference=reference,
        region=region,
        camera=camera,
        noise_floor=noise_floor,
        consistency=consistency,
        bins=bins,
        **(params or {}),
    )
    flow, stats, hist = result.flow, result.stats, result.histogram
    out = result.to_dict(y_axis=y_axis)  # type: ignore[arg-type]
    if expect is not None:
        out["expected"] = expectation(stats.dominant_direction, expect)
    return out, flow, stats, hist


def expectation(direction: float, expect: Any) -> dict[str, Any]:
    """Where ``direction`` (deg) lies against ``expect``: its deviation and the verdict."""
    moving = bool(np.isfinite(direction))
    dev = float(motion.angle_difference(direction, expect.center)) if moving else None
    return {
        "direction_deg": expect.center,
        "tolerance_deg": expect.tolerance,
        "deviation_deg": dev,
        # nothing moving counts as not deviating, as in video alerts
        "within": True if dev is None else abs(dev) <= expect.tolerance,
    }


def png(rgb: np.ndarray) -> bytes:
    """An RGB image as PNG bytes."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 RGB image
        raise RuntimeError("could not encode a PNG")
    return buf.tobytes()


def data_url(data: bytes, media_type: str = "image/png") -> str:
    return f"data:{media_type};base64,{base64.b64encode(data).decode('ascii')}"


def pictures(
    first: np.ndarray, flow: Any, stats: Any, hist: Any, reference: str
) -> dict[str, bytes]:
    """PNGs of a pair: ``color`` (flow with its legend), ``arrows`` (over ``first``,
    RGB or gray), ``rose`` (the direction histogram, dominant direction marked)."""
    from .. import viz

    out = {
        "color": png(viz.flow_with_legend(flow, reference=reference)),
        "arrows": png(viz.arrows(first, flow, noise_floor=stats.noise_floor, reference=reference)),
    }
    with _PYPLOT:
        import matplotlib.pyplot as plt

        fig = viz.rose(hist, stats=stats)
        try:
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=100)
        finally:
            plt.close(fig)
    out["rose"] = buf.getvalue()
    return out


def timeline_png(
    rows: list[dict[str, Any]], events: list[dict[str, Any]], path: Any, **kw: Any
) -> None:
    """:func:`flowdir.viz.timeline` as a PNG at ``path``, one figure at a time."""
    from .. import viz

    with _PYPLOT:
        viz.timeline(rows, events=events, path=path, **kw)
