"""Short synthetic clips for the video tests, written with PyAV (exact motion, known times)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flowdir.evaluate import Texture
from flowdir.objects import synthetic


def write_clip(
    path: Path, frames: Sequence[np.ndarray], times: Sequence[float], *, crf: int = 12
) -> Path:
    """Encode gray float frames at the given presentation times (s): libx264 at ``crf``."""
    return synthetic.write_clip(path, frames, times, crf=crf)


def moving_texture(shape, positions, seed=0):
    """Frames of one texture at the given (x, y) offsets (px): frame k shows T(p − pos_k)."""
    tex = Texture.random(seed)
    return [tex.render(shape, offset=(-x, -y)) for x, y in positions]


def constant_motion_clip(path, *, velocity=(2.0, -1.0), n=20, fps=25.0, shape=(96, 128), seed=0):
    """A texture moving ``velocity`` px per frame, at a constant frame rate."""
    pos = [(k * velocity[0], k * velocity[1]) for k in range(n)]
    return write_clip(path, moving_texture(shape, pos, seed), [k / fps for k in range(n)])
