"""flowdir: which way things move and how fast, from a displacement or from optical flow.

>>> import flowdir
>>> round(float(flowdir.compute(15, -8, dt=0.04).direction), 2)
28.07

The main entry points, imported on first use (so the calculator starts fast):

* :func:`compute` — the calculator (:mod:`flowdir.motion`);
* :func:`estimate` — optical flow between two frames → :class:`FlowField`;
* :func:`analyze_pair` — two frames → dominant direction, speed, camera motion;
* :func:`track`, :func:`analyze_video` — direction and speed over a video, with its
  options in one :class:`AnalysisOptions`.
"""

from __future__ import annotations

import os
from typing import Any

# flowdir's per-pair work has only small vector products (a few 10 000 elements), which
# OpenBLAS splits over its own threads; beside the pipeline's threads those contend for
# the cores: a 19 000-element dot product took 6.6 ms instead of 39 µs on a loaded
# 2-core machine. One BLAS thread, unless the user chose otherwise; it has to be set
# before numpy loads OpenBLAS, so here (a program that imported numpy first keeps its own).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from .motion import FlowdirError, compute

__all__ = [
    "AnalysisOptions",
    "FlowField",
    "FlowdirError",
    "OptionError",
    "analyze_pair",
    "analyze_video",
    "compute",
    "estimate",
    "track",
]

_LAZY = {
    "estimate": ("flowdir.estimators", "estimate"),
    "analyze_pair": ("flowdir.pair", "analyze_pair"),
    "FlowField": ("flowdir.field", "FlowField"),
    "track": ("flowdir.video", "track"),
    "analyze_video": ("flowdir.video", "analyze_video"),
    "AnalysisOptions": ("flowdir.video", "AnalysisOptions"),
    "OptionError": ("flowdir.video", "OptionError"),
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'flowdir' has no attribute {name!r}")
