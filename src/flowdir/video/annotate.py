"""The annotated video: frames with arrows and a compass, encoded at their true times.

:class:`AnnotatedWriter` encodes RGB frames with PyAV (H.264 where available,
else MPEG-4) on a millisecond time base, into a temporary file that replaces the
target on :meth:`~AnnotatedWriter.close`. The drawing itself is
:func:`flowdir.viz.annotate_frame`.
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..motion import FlowdirError

_MS = Fraction(1, 1000)  # millisecond timestamps


class AnnotatedWriter:
    """Encodes annotated frames with PyAV at their true timestamps."""

    def __init__(self, path: Path, width: int, height: int, fps: float | None) -> None:
        from fractions import Fraction

        import av

        if not path.parent.exists():
            raise FlowdirError(f"{path}: the folder {path.parent} does not exist")
        self.path = path
        self.tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
        self.c = av.open(str(self.tmp), "w")
        codec = "libx264" if "libx264" in av.codecs_available else "mpeg4"
        rate = Fraction(fps).limit_denominator(1001) if fps else Fraction(30)
        self.s = self.c.add_stream(codec, rate=rate)
        self.s.width, self.s.height, self.s.pix_fmt = width, height, "yuv420p"
        self.s.codec_context.time_base = self.s.time_base = _MS
        self._last = -1

    def write(self, rgb: NDArray[np.uint8], t: float) -> None:
        import av

        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        pts = max(int(round(t * 1000)), self._last + 1)
        frame.pts, frame.time_base = pts, _MS  # not s.time_base: the muxer may change it
        self._last = pts
        for packet in self.s.encode(frame):
            self.c.mux(packet)

    def close(self) -> None:
        for packet in self.s.encode():
            self.c.mux(packet)
        self.c.close()
        os.replace(self.tmp, self.path)
