"""Two frames → the JSON answer and pictures that ``flowdir pair`` gives, for the web.

Used by ``POST /api/v1/flow`` and by video jobs (for the pictures of one pair).
The numbers come from :func:`flowdir.pair.analyze_pair`; the pictures from
:func:`flowdir.viz.pair_pictures`.
"""

from __future__ import annotations

import base64
from typing import Any

import numpy as np

from .. import motion

__all__ = ["analyse_pair", "data_url", "expectation", "timeline_png"]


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


def data_url(data: bytes, media_type: str = "image/png") -> str:
    return f"data:{media_type};base64,{base64.b64encode(data).decode('ascii')}"


def timeline_png(
    rows: list[dict[str, Any]], events: list[dict[str, Any]], path: Any, **kw: Any
) -> None:
    """:func:`flowdir.viz.timeline` as a PNG at ``path``, one figure at a time."""
    from .. import viz

    with viz.PYPLOT_LOCK:
        viz.timeline(rows, events=events, path=path, **kw)
