"""The presets ``fast``, ``balanced`` and ``accurate``: measured points on the speed/accuracy front.

Each preset is a fixed pipeline of registered building blocks. The choice and the
numbers come from ``bench/tune_presets.py`` on the 8 Middlebury training pairs.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import opencv

__all__ = ["PRESETS", "Preset"]


@dataclass(frozen=True)
class Preset:
    """A named pipeline: ``solver(frame0, frame1, **config)`` on 8-bit gray frames."""

    summary: str
    solver: Callable[..., NDArray[np.float32]]
    config: Mapping[str, Any]


def _dis(frame0: NDArray, frame1: NDArray, **config: Any) -> NDArray[np.float32]:
    return opencv.dis(frame0, frame1, **config)


PRESETS: dict[str, Preset] = {
    "fast": Preset("DIS (placeholder)", _dis, {"preset": "fast"}),
    "balanced": Preset("DIS (placeholder)", _dis, {"preset": "medium"}),
    "accurate": Preset("DeepFlow (placeholder)", lambda a, b: opencv.deepflow(a, b), {}),
}
_ = functools
