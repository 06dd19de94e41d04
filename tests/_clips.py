"""Short synthetic clips for the video tests, written with PyAV (exact motion, known times)."""

from __future__ import annotations

from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from flowdir.evaluate import Texture


def write_clip(
    path: Path,
    frames: Sequence[np.ndarray],
    times: Sequence[float],
    *,
    codec: str = "libx264",
    crf: int = 12,
) -> Path:
    """Encode gray float frames at the given presentation times (s)."""
    h, w = frames[0].shape
    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=30)
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        tb = Fraction(1, 1000)  # the muxer may change s.time_base; frames keep this one
        s.codec_context.time_base = s.time_base = tb
        if codec == "libx264":
            s.options = {"crf": str(crf), "preset": "veryfast"}
        for img, t in zip(frames, times, strict=True):
            g = np.clip(np.round(img), 0, 255).astype(np.uint8)
            f = av.VideoFrame.from_ndarray(np.dstack([g, g, g]), format="rgb24")
            f.pts, f.time_base = int(round(t * 1000)), tb
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


def moving_texture(shape, positions, seed=0):
    """Frames of one texture at the given (x, y) offsets (px): frame k shows T(p − pos_k)."""
    tex = Texture.random(seed)
    return [tex.render(shape, offset=(-x, -y)) for x, y in positions]


def constant_motion_clip(path, *, velocity=(2.0, -1.0), n=20, fps=25.0, shape=(96, 128), seed=0):
    """A texture moving ``velocity`` px per frame, at a constant frame rate."""
    pos = [(k * velocity[0], k * velocity[1]) for k in range(n)]
    return write_clip(path, moving_texture(shape, pos, seed), [k / fps for k in range(n)])
