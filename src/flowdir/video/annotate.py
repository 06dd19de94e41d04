"""The annotated video: frames with arrows and a compass, encoded at their true times.

:class:`AnnotatedWriter` encodes RGB frames with PyAV (H.264 where available,
else MPEG-4) on a millisecond time base, into a temporary file that replaces the
target on :meth:`~AnnotatedWriter.close`. The drawing itself is
:func:`flowdir.viz.annotate_frame`.

Encoding runs in a thread of its own, off the pipeline's critical path: ``write``
hands the frame to a bounded queue (it blocks while the queue is full, so a slow
encoder slows the producer instead of filling memory), or a function that draws it
(:func:`flowdir.viz.annotation`: the video's pipeline then draws in this thread, not
in the one that hands its pairs to the workers), the thread converts it to
YUV 4:2:0 (OpenCV, several times cheaper than PyAV's RGB conversion) and encodes it
with libx264 at ``preset``, using libx264's own threads. The default is ``ultrafast``:
drawn arrows and text are detail x264 pays for, and on a 640×480 annotated frame of a
moving texture ``veryfast`` costs 10.5 ms of CPU, ``superfast`` 6.0 ms and ``ultrafast``
2.9 ms (for a file about twice ``superfast``'s at the same ``crf``), against about 27 ms
for the flow and statistics of the pair: the slower presets made the annotated run
several tenths slower than the run without. An error in the thread is raised, once, as a
:class:`~flowdir.motion.FlowdirError` naming the file by the next ``write`` or by
``close``.
"""

from __future__ import annotations

import contextlib
import os
import queue
import threading
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..motion import FlowdirError

__all__ = ["AnnotatedWriter"]

_MS = Fraction(1, 1000)  # millisecond timestamps
_END = object()


class AnnotatedWriter:
    """Encodes annotated frames with PyAV at their true timestamps, in a thread.

    Parameters
    ----------
    path : Path
        The video to write (``.mp4``); its folder must exist.
    width, height : int
        Frame size. H.264 in 4:2:0 needs even sizes: an odd last column or row is
        left out.
    fps : float or None
        The nominal rate written in the file (30 when unknown); each frame keeps
        its own timestamp.
    preset, crf, tune : str, int, str or None
        libx264's speed preset, quality (0 lossless … 51; 23 is its default) and
        tuning (``"zerolatency"`` for a live preview: no frames held back).
    queue_size : int
        Frames waiting for the encoder at most; ``write`` blocks beyond.
    threads : int
        libx264's threads (0: its own choice from the cores).

    ``write`` keeps a reference to the array it is given until the frame is
    encoded: hand it a new array each time (as :func:`~flowdir.viz.annotate_frame`
    does), or a copy; or a function that returns the frame, called in the encoder's
    thread.
    """

    def __init__(
        self,
        path: Path,
        width: int,
        height: int,
        fps: float | None,
        *,
        preset: str = "ultrafast",
        crf: int = 23,
        tune: str | None = None,
        queue_size: int = 8,
        threads: int = 0,
    ) -> None:
        import av

        path = Path(path)
        if not path.parent.exists():
            raise FlowdirError(f"{path}: the folder {path.parent} does not exist")
        self.path = path
        self.tmp = path.with_name(f".{path.stem}.{os.getpid()}.{id(self):x}.tmp{path.suffix}")
        self.width, self.height = int(width) & ~1, int(height) & ~1
        if self.width < 2 or self.height < 2:
            raise FlowdirError(f"{path}: a {width}×{height} frame is too small to encode")
        try:
            self.tmp.open("wb").close()  # PyAV opens the file at the first packet: fail now
            self.c = av.open(str(self.tmp), "w")
        except (OSError, av.error.FFmpegError) as exc:
            with contextlib.suppress(OSError):
                self.tmp.unlink()
            raise self._error(exc) from None
        h264 = "libx264" in av.codecs_available
        rate = Fraction(fps).limit_denominator(1001) if fps else Fraction(30)
        self.s = self.c.add_stream("libx264" if h264 else "mpeg4", rate=rate)
        self.s.width, self.s.height, self.s.pix_fmt = self.width, self.height, "yuv420p"
        self.s.codec_context.time_base = self.s.time_base = _MS
        self.s.codec_context.thread_count = int(threads)
        if h264:
            opts = {"preset": preset, "crf": str(int(crf))}
            if tune:
                opts["tune"] = tune
            self.s.options = opts
        self._last = -1
        self._q: queue.Queue[Any] = queue.Queue(max(1, int(queue_size)))
        self._exc: BaseException | None = None
        self._raised = False
        self._closed = False
        self._t = threading.Thread(target=self._run, name="flowdir-encode", daemon=True)
        self._t.start()

    # --- the producer's side ----------------------------------------------------

    def write(self, rgb: NDArray[np.uint8] | Callable[[], NDArray[np.uint8]], t: float) -> None:
        """Queue one RGB frame (H, W, 3) shown at ``t`` seconds, or a function without
        arguments that returns it (drawn in the encoder's thread; a frame it gets wrong
        is the encoder's error, raised as such); blocks while the queue is full. Times
        are kept in order: a frame at or before the one before it is shown a millisecond
        after it."""
        if self._closed:
            raise FlowdirError(f"{self.path}: the annotated video is closed")
        self._check()
        a = rgb if callable(rgb) else self._frame(rgb)
        pts = max(int(round(t * 1000)), self._last + 1)
        self._last = pts
        self._put((a, pts))

    def _frame(self, rgb: NDArray[np.uint8]) -> NDArray[np.uint8]:
        a = np.asarray(rgb)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            raise FlowdirError(f"{self.path}: frames must be RGB uint8 (H, W, 3); got {a.shape}")
        if a.shape[0] < self.height or a.shape[1] < self.width:
            raise FlowdirError(
                f"{self.path}: a {a.shape[1]}×{a.shape[0]} frame in a "
                f"{self.width}×{self.height} video"
            )
        return a

    def close(self) -> None:
        """Encode what is queued, flush the encoder, finish the file and move it into
        place. An encoder error not raised yet is raised now; after one, the
        temporary file is removed."""
        if self._closed:
            return
        self._closed = True
        if self._t.is_alive():
            self._put(_END)
            self._t.join()
        if self._exc is not None:
            with contextlib.suppress(OSError):
                self.tmp.unlink()
            if not self._raised:
                self._raised = True
                raise self._error(self._exc)
            return
        try:
            os.replace(self.tmp, self.path)
        except OSError as exc:
            raise self._error(exc) from None

    def __enter__(self) -> AnnotatedWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _put(self, item: Any) -> None:
        while True:
            try:
                self._q.put(item, timeout=0.1)
                return
            except queue.Full:
                if not self._t.is_alive():  # it died with the queue full: nothing takes it
                    if item is not _END:
                        self._check()
                    return

    def _check(self) -> None:
        if self._exc is not None and not self._raised:
            self._raised = True
            raise self._error(self._exc)

    def _error(self, exc: BaseException) -> FlowdirError:
        why = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        return FlowdirError(f"{self.path}: cannot write the annotated video ({why})")

    # --- the encoder's thread ---------------------------------------------------

    def _run(self) -> None:
        import av

        # The I420 array as the frame's planes, not copied into new ones (0.07 against
        # 0.22 ms a 640×480 frame, the same file): the frame holds a reference to the
        # array, a new one each frame, and libx264 copies the picture as it is sent.
        # A PyAV without it for yuv420p: the copy.
        wrap = av.VideoFrame.from_ndarray
        with contextlib.suppress(AttributeError, ValueError, TypeError):
            probe = np.zeros((6, 4), np.uint8)
            av.VideoFrame.from_numpy_buffer(probe, format="yuv420p")
            wrap = av.VideoFrame.from_numpy_buffer
        try:
            try:
                while True:
                    item = self._q.get()
                    if item is _END:
                        break
                    rgb, pts = item
                    if callable(rgb):
                        rgb = self._frame(rgb())
                    rgb = rgb[: self.height, : self.width]
                    yuv = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2YUV_I420)
                    frame = wrap(yuv, format="yuv420p")
                    # the frame's own time base, not the stream's: the muxer may change it
                    frame.pts, frame.time_base = pts, _MS
                    for packet in self.s.encode(frame):
                        self.c.mux(packet)
                for packet in self.s.encode():
                    self.c.mux(packet)
            finally:
                self.c.close()
        except BaseException as exc:  # raised in the producer's thread
            self._exc = exc
            while True:  # let a blocked producer go on: its frames are not encoded
                try:
                    self._q.get_nowait()
                except queue.Empty:
                    break
