"""Frames with true timestamps: the sources a video analysis reads.

Sources yield :class:`Frame` objects in order, each with the time it was shown:

* video files through PyAV, ``t = pts × time_base`` (so Δt is right for
  variable frame rates too). The decoder gives pictures in presentation order,
  but a file whose packets carry wrong pts (B-frames muxed with decode-order
  pts, or a muxer writing non-monotonic pts) hands them on out of order; the
  timestamps of a small window of frames (:data:`REORDER_WINDOW`) are sorted and
  given to the pictures in the decoder's order, and ``source.retimed`` counts the
  frames whose pts came out of order;
* image sequences (a folder or a glob), ``t = index / fps``;
* cameras and network streams (an integer index or an rtsp/http URL) through
  OpenCV's VideoCapture, ``t`` = the capture time the backend stamps each frame
  with (``CAP_PROP_POS_MSEC``: V4L2's buffer timestamp, FFmpeg's pts) while it
  increases and agrees with the wall clock, else the wall-clock time the frame
  was read (``info.clock`` says which). A live source keeps only its newest
  frame: the driver is asked for one buffer, and frames the analysis is too busy
  for are dropped (``skipped["stale"]``), so the lag stays bounded.

:func:`open_source` picks the source from what it is given and applies the
range options (``start``/``end`` in seconds, ``step`` in frames, ``scale``,
``max_frames``). A source's ``skipped`` counts the frames the pipeline dropped
(``repeated_timestamp``: no time after the frame before; ``out_of_order``: a
time before it, beyond what the window sorts; ``stale``: a live frame replaced
by a newer one before it was processed). ``_Prefetch`` runs a source in a
thread a few frames ahead, so decoding goes on beside the flow.
"""

from __future__ import annotations

import glob as globlib
import heapq
import math
import os
import queue
import re
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .. import motion
from ..motion import FlowdirError

__all__ = [
    "IMAGE_EXTENSIONS",
    "CameraSource",
    "Frame",
    "ImageSequenceSource",
    "SourceInfo",
    "StreamProblem",
    "VideoFileSource",
    "open_source",
]

#: Frames whose timestamps a video file source sorts (decode-order pts of B-frames
#: are a few frames off; each held frame costs memory).
REORDER_WINDOW = 8

#: Frames of at least this many px (1280×720 and up) are decoded with slice threads
#: only: FFmpeg's frame threads (``AUTO``, one per core + 1) each hold pictures of their
#: own, 14 MB more at 1080p (42 → 56 MB with the reorder window's 8 frames), and such
#: frames cost the flow 20× what they cost the decoder (1080p H.264: ≈2 vs ≈100 ms CPU),
#: so decoding keeps up on one thread (the pipeline's decoding thread, beside the flow).
SLICE_THREADS_FROM = 1280 * 720

#: Bytes of decoded frames :class:`_Prefetch` holds ahead at most (2 to 4 frames):
#: 4 frames up to 1 MP gray, 2 of 1080p.
PREFETCH_BYTES = 4 << 20

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".webp")


@dataclass
class Frame:
    """One decoded frame.

    Attributes
    ----------
    index : int
        Position in the source (0-based, counting every frame, also skipped ones).
    t : float
        Presentation time in seconds from the start of the source.
    gray : ndarray (H, W) uint8
        The frame as gray levels (after any scaling), what flow is computed on.
    color : ndarray (H, W, 3) uint8 or None
        RGB, only when the source was asked for colour (annotated video).
    """

    index: int
    t: float
    gray: NDArray[np.uint8]
    color: NDArray[np.uint8] | None = None


@dataclass
class SourceInfo:
    """What is known about a source before reading it."""

    name: str
    kind: str  # "file", "images" or "camera"
    width: int
    height: int
    fps: float | None  # nominal frame rate, if the source states one
    duration: float | None  # seconds, if known
    frames: int | None  # frame count, if known
    #: a camera's timestamps: "capture" (the backend's, CAP_PROP_POS_MSEC) or "read"
    #: (the wall clock when read; from the first frame, or from where the capture
    #: clock stopped increasing); None for files and images, timed by the file
    clock: str | None = None


class StreamProblem(Exception):
    """The source broke off mid-stream; what came before it is good."""

    def __init__(self, t: float | None, message: str) -> None:
        where = "" if t is None else f" after t={t:.3f} s"
        super().__init__(f"{message}{where}")
        self.t = t
        self.message = message


@dataclass(frozen=True)
class _Options:
    start: float | None = None
    end: float | None = None
    step: int = 1
    scale: float | None = None
    max_frames: int | None = None
    color: bool = False

    def size(self, w: int, h: int) -> tuple[int, int]:
        if self.scale is None:
            return w, h
        return max(8, int(round(w * self.scale)) // 2 * 2), max(
            8, int(round(h * self.scale)) // 2 * 2
        )


class _Source:
    info: SourceInfo
    opts: _Options
    #: frames whose timestamps came out of order and were put in order
    retimed: int = 0
    #: frames per second to find a frame's index from its time (None: ``info.fps``)
    index_rate: float | None = None
    #: a live source (camera, stream): prefetch keeps only the newest frame
    live: bool = False

    @property
    def skipped(self) -> dict[str, int]:
        """Frames dropped by the pipeline, by reason (``repeated_timestamp``, ``out_of_order``)."""
        d = self.__dict__.get("_skipped")
        if d is None:
            d = self.__dict__["_skipped"] = {"repeated_timestamp": 0, "out_of_order": 0}
        return d

    def _frames(self) -> Iterator[tuple[int, float, Any]]:  # (index, t, raw)
        raise NotImplementedError

    def _convert(self, raw: Any) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:
        return self._kept(self.opts.max_frames)

    def _kept(self, max_frames: int | None) -> Iterator[Frame]:
        """The frames the range options keep, at most ``max_frames`` (None: all)."""
        o = self.opts
        seen = kept = 0
        for index, t, raw in self._frames():
            if o.start is not None and t < o.start - 1e-9:
                continue
            aligned = seen % o.step == 0
            seen += 1
            if not aligned:
                continue
            gray, color = self._convert(raw)
            # read-only: a frame is shared by two pairs, and what is derived from it
            # once (its half-resolution copy, estimators._frames.pyr_down) is kept
            gray.flags.writeable = False
            yield Frame(index, t, gray, color)
            kept += 1
            if o.end is not None and t >= o.end - 1e-9:
                return  # this frame closed the last pair that starts before `end`
            if max_frames is not None and kept >= max_frames:
                return


class VideoFileSource(_Source):
    """A video file decoded by PyAV, with each frame's real timestamp."""

    def __init__(self, path: str | Path, opts: _Options) -> None:
        import av

        self.path = Path(path)
        self.opts = opts
        if not self.path.exists():
            raise FlowdirError(f"{self.path}: no such file")
        if self.path.is_dir():
            raise FlowdirError(f"{self.path}: is a folder; give --fps to read it as images")
        if self.path.stat().st_size == 0:
            raise FlowdirError(f"{self.path}: the file is empty")
        try:
            with av.open(str(self.path)) as c:
                if not c.streams.video:
                    raise FlowdirError(f"{self.path}: has no video stream")
                s = c.streams.video[0]
                if s.codec_context.width <= 0:
                    raise FlowdirError(f"{self.path}: the video stream has no frame size")
                dur = (
                    float(s.duration * s.time_base)
                    if s.duration
                    else (c.duration / 1e6 if c.duration else None)
                )
                rate = float(s.average_rate) if s.average_rate else None
                # a short clip's average rate counts its last frame's duration (20
                # frames at 25 fps read 25.2); the stream's own rate, where it agrees
                guess = float(s.guessed_rate) if s.guessed_rate else None
                if rate and guess and abs(guess - rate) <= 0.05 * rate:
                    self.index_rate = guess
                w, h = opts.size(s.codec_context.width, s.codec_context.height)
                self.info = SourceInfo(str(self.path), "file", w, h, rate, dur, s.frames or None)
        except av.error.FFmpegError as exc:
            raise FlowdirError(
                f"{self.path}: not a video that can be read ({_av_message(exc)})"
            ) from None

    def _frames(self) -> Iterator[tuple[int, float, Any]]:
        import av
        from av.video.reformatter import VideoReformatter

        w, h = self.info.width, self.info.height
        self._size = (w, h)
        self._to_gray, self._to_rgb = VideoReformatter(), VideoReformatter()
        container = av.open(str(self.path))
        try:
            stream = container.streams.video[0]
            cc = stream.codec_context
            large = (cc.width or w) * (cc.height or h) >= SLICE_THREADS_FROM
            # frame threads: decoding keeps up with the flow of small frames
            stream.thread_type = "SLICE" if large else "AUTO"
            t0 = None
            start = self.opts.start
            if start:
                container.seek(int(start / stream.time_base), stream=stream, backward=True)
            index = -1
            last_t = None  # the highest time handed on
            origin = stream.start_time or 0
            # pictures in the decoder's (presentation) order, and their pts sorted: a
            # file with out-of-order pts gets each picture the window's lowest time
            pictures: list[Any] = []
            times: list[int] = []
            high_pts = None
            self.retimed = 0

            def hand_on() -> tuple[int, float, Any]:
                nonlocal index, t0, last_t
                frame = pictures.pop(0)
                t = float((heapq.heappop(times) - origin) * stream.time_base)
                index += 1
                if t0 is None and start:
                    # after a seek the index is unknown; count from the stream rate
                    rate = float(stream.average_rate or 0) or None
                    index = int(round(t * rate)) if rate else index
                t0 = t
                last_t = t if last_t is None else max(last_t, t)
                return index, t, frame

            try:
                for frame in container.decode(stream):
                    if frame.pts is None:
                        continue
                    if high_pts is not None and frame.pts < high_pts:
                        self.retimed += 1
                    high_pts = frame.pts if high_pts is None else max(high_pts, frame.pts)
                    pictures.append(frame)
                    heapq.heappush(times, frame.pts)
                    if len(pictures) >= REORDER_WINDOW:
                        yield hand_on()
                while pictures:
                    yield hand_on()
            except av.error.FFmpegError as exc:
                raise StreamProblem(
                    last_t, f"{self.path}: decoding failed ({_av_message(exc)})"
                ) from None
            stated = self.info.duration
            frame_time = 1.0 / self.info.fps if self.info.fps else 0.0
            if (
                stated is not None
                and last_t is not None
                and self.opts.end is None
                and last_t < stated - 3 * frame_time - 0.05
            ):
                # FFmpeg stops quietly at a cut-off end: compare the highest time seen
                # with what the file states
                raise StreamProblem(
                    last_t,
                    f"{self.path}: the video ends before its stated "
                    f"duration of {stated:.3f} s (truncated?)",
                )
        finally:
            container.close()

    def _convert(self, frame: Any) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
        w, h = self._size
        # One reformatter per output format: a frame's own reformat() shares one
        # converter, which gray then RGB rebuild on every frame (1.1 → 0.4 ms CPU per
        # 640×480 frame with colour); one thread, as this thread is decoding's own.
        gray = self._to_gray.reformat(frame, w, h, "gray", threads=1).to_ndarray()
        color = None
        if self.opts.color:
            color = self._to_rgb.reformat(frame, w, h, "rgb24", threads=1).to_ndarray()
        return np.ascontiguousarray(gray), color


def _av_message(exc: Exception) -> str:
    return getattr(exc, "strerror", None) or str(exc)


def _natural_key(p: str) -> list[Any]:
    return [int(s) if s.isdigit() else s.lower() for s in re.split(r"(\d+)", p)]


class ImageSequenceSource(_Source):
    """A folder or glob of images, in natural order (frame2 before frame10), at ``fps``."""

    def __init__(self, pattern: str | Path, fps: float, opts: _Options) -> None:
        self.opts = opts
        p = str(pattern)
        if os.path.isdir(p):
            files = [str(f) for f in Path(p).iterdir() if f.suffix.lower() in IMAGE_EXTENSIONS]
        else:
            files = [f for f in globlib.glob(p) if Path(f).suffix.lower() in IMAGE_EXTENSIONS]
        if not files:
            raise FlowdirError(f"{p}: no images found (looked for {', '.join(IMAGE_EXTENSIONS)})")
        self.files = sorted(files, key=_natural_key)
        self.fps = float(1.0 / motion.resolve_dt(fps=fps))
        first = cv2.imread(self.files[0], cv2.IMREAD_GRAYSCALE)
        if first is None:
            raise FlowdirError(f"{self.files[0]}: not an image that can be read")
        w, h = opts.size(first.shape[1], first.shape[0])
        self._native = first.shape
        self.info = SourceInfo(
            p, "images", w, h, self.fps, len(self.files) / self.fps, len(self.files)
        )

    def _frames(self) -> Iterator[tuple[int, float, Any]]:
        first = 0
        if self.opts.start:
            first = max(0, int(math.ceil(self.opts.start * self.fps - 1e-9)))
        for i in range(first, len(self.files)):
            yield i, i / self.fps, self.files[i]

    def _convert(self, path: str) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
        img = cv2.imread(path, cv2.IMREAD_COLOR if self.opts.color else cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise StreamProblem(None, f"{path}: not an image that can be read")
        if img.shape[:2] != self._native[:2]:
            raise StreamProblem(
                None,
                f"{path}: is {img.shape[1]}×{img.shape[0]}, the sequence "
                f"started at {self._native[1]}×{self._native[0]}",
            )
        size = (self.info.width, self.info.height)
        if size != (img.shape[1], img.shape[0]):
            img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        if self.opts.color:
            rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
            return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), rgb
        return img, None


def _quiet_capture(spec: str | int) -> cv2.VideoCapture:
    """``cv2.VideoCapture(spec)`` without OpenCV's ``[ WARN ]`` lines on stderr for a
    camera that is not there (flowdir's own error says so, once)."""
    logging = getattr(getattr(cv2, "utils", None), "logging", None)
    if logging is None:  # pragma: no cover - every OpenCV 4 has it
        return cv2.VideoCapture(spec)
    level = logging.getLogLevel()
    logging.setLogLevel(logging.LOG_LEVEL_ERROR)
    try:
        return cv2.VideoCapture(spec)
    finally:
        logging.setLogLevel(level)


#: Seconds (plus 1 % of the time elapsed, for clock drift) the capture clock may
#: stray from the read clock before it is not believed: a reader that keeps up
#: reads a frame within a few frame times of its capture, and a backend whose
#: CAP_PROP_POS_MSEC is in the wrong unit or restarts strays far more.
CLOCK_SLACK = 1.0


class CameraSource(_Source):
    """A camera index or network stream through OpenCV, timed by its capture clock.

    ``t`` of a frame is its capture time from the backend (``CAP_PROP_POS_MSEC``,
    V4L2's buffer timestamp) relative to the first frame's, while that clock is
    usable: not negative, strictly increasing, and within :data:`CLOCK_SLACK` of
    the wall clock since the first frame. Otherwise (a backend that gives 0, or
    the same time twice) frames are timed from then on by when they are read,
    continuing the times before; ``info.clock`` says which. Read times are wrong
    by the time a frame waited in the driver's buffers, so the driver is asked for
    one buffer (``CAP_PROP_BUFFERSIZE``; ``buffer_size_set`` says if it agreed).
    """

    live = True

    def __init__(self, spec: str | int, opts: _Options) -> None:
        self.opts = opts
        self.spec = spec
        self.cap = _quiet_capture(spec)
        if not self.cap.isOpened():
            raise FlowdirError(f"{spec}: cannot open the camera or stream")
        # the newest frame, not one that waited behind three others (V4L2 asks for
        # 4 buffers); backends that cannot say so return False
        self.buffer_size_set = bool(self.cap.set(cv2.CAP_PROP_BUFFERSIZE, 1))
        w = int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        fps = self.cap.get(cv2.CAP_PROP_FPS) or None
        w, h = opts.size(w, h)
        self.info = SourceInfo(str(spec), "camera", w, h, fps, None, None)

    def _frames(self) -> Iterator[tuple[int, float, Any]]:
        index = -1
        first: tuple[float, float] | None = None  # (read s, capture ms) of frame 0
        last: tuple[float, float, float] | None = None  # (read s, capture ms, t)
        capture = True  # the capture clock is believed so far
        try:
            while True:
                ok, img = self.cap.read()
                now = time.monotonic()
                if not ok:
                    return
                ms = float(self.cap.get(cv2.CAP_PROP_POS_MSEC)) if capture else math.nan
                index += 1
                if first is None or last is None:
                    first = (now, ms)
                    capture = math.isfinite(ms) and ms >= 0
                    t = 0.0
                else:
                    since_read = now - first[0]
                    since_capture = (ms - first[1]) / 1e3
                    capture = (
                        capture
                        and math.isfinite(ms)
                        and ms > last[1]
                        and abs(since_capture - since_read) <= CLOCK_SLACK + 0.01 * since_read
                    )
                    # a clock that went wrong: read times on from the last good frame
                    t = since_capture if capture else last[2] + (now - last[0])
                last = (now, ms, t)
                self.info.clock = "capture" if capture else "read"  # once read, read on
                yield index, t, img
        finally:
            self.cap.release()

    def _convert(self, img: NDArray) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
        size = (self.info.width, self.info.height)
        if size != (img.shape[1], img.shape[0]):
            img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
        return gray, (cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if self.opts.color else None)


def open_source(
    source: str | int | Path,
    *,
    fps: float | None = None,
    start: float | None = None,
    end: float | None = None,
    step: int = 1,
    scale: float | None = None,
    max_frames: int | None = None,
    color: bool = False,
) -> _Source:
    """Open a video file, an image sequence or a camera/stream as an iterable of frames.

    Parameters
    ----------
    source : str, int or Path
        A video file; a folder or glob of images (needs ``fps``); a camera index
        (int or digits) or an ``rtsp://``, ``http(s)://`` URL.
    fps : float, optional
        Frame rate of an image sequence. Video files carry their own timestamps.
    start, end : float, optional
        Seconds: frames from ``start`` on; pairs whose first frame is before ``end``
        (the frame at ``end`` closes the last pair), so chunks [a, b), [b, c) tile
        a video without losing or repeating a pair.
    step : int
        Keep every ``step``-th frame: pairs are ``step`` frames apart.
    scale : float, optional
        Resize factor applied on decoding (0.5 halves width and height).
    max_frames : int, optional
        Stop after this many kept frames.
    color : bool
        Also decode RGB (for annotated video).
    """
    if not isinstance(step, int) or step < 1:
        raise FlowdirError(f"step must be a whole number ≥ 1 of frames; got {step!r}")
    if scale is not None and not (0 < scale <= 4 and math.isfinite(scale)):
        raise FlowdirError(f"scale must be > 0 and ≤ 4; got {scale!r}")
    for name, v in (("start", start), ("end", end)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise FlowdirError(f"{name} must be ≥ 0 seconds; got {v!r}")
    if start is not None and end is not None and end <= start:
        raise FlowdirError(f"end ({end} s) must be after start ({start} s)")
    if max_frames is not None and max_frames < 2:
        raise FlowdirError(f"max_frames must be ≥ 2 (a pair); got {max_frames!r}")
    opts = _Options(start, end, step, scale, max_frames, color)
    text = str(source)
    if isinstance(source, int) or text.isdigit():
        return CameraSource(int(text), opts)
    if re.match(r"^(rtsp|rtmp|https?|udp|tcp)://", text):
        return CameraSource(text, opts)
    looks_like_images = (
        os.path.isdir(text)
        or any(ch in text for ch in "*?[")
        or (Path(text).suffix.lower() in IMAGE_EXTENSIONS)
    )
    if looks_like_images:
        if fps is None:
            raise FlowdirError(f"{text}: an image sequence needs --fps (frames per second)")
        return ImageSequenceSource(text, fps, opts)
    if fps is not None:
        raise FlowdirError("--fps is for image sequences; a video file has its own timestamps")
    return VideoFileSource(text, opts)


def prefetch_depth(info: SourceInfo, color: bool = False) -> int:
    """How many frames of ``info``'s size :class:`_Prefetch` holds ahead (2 to 4):
    as many as :data:`PREFETCH_BYTES` hold (gray, plus RGB with ``color``)."""
    size = max(1, info.width * info.height * (4 if color else 1))
    return max(2, min(4, PREFETCH_BYTES // size))


class _Prefetch:
    """Runs an iterator in a thread, a few items ahead (decoding beside the flow).

    A live source (``it.live``, a camera) is read as fast as it delivers, and only
    its newest frame is kept: a frame not taken before the next one comes is
    dropped and counted in ``it.skipped["stale"]``, so a consumer that falls behind
    gets the newest frame with a bounded lag instead of an ever older one. Files
    and images keep every frame (the producer waits for the consumer).
    """

    _END = object()

    def __init__(self, it: Iterable[Any], depth: int = 4) -> None:
        live = it if isinstance(it, _Source) and it.live else None
        self._live = live is not None
        self._skipped = None if live is None else live.skipped
        # a live source's max_frames counts the frames handed on, not the stale ones
        self._limit = None if live is None else live.opts.max_frames
        source = iter(it) if live is None else live._kept(None)
        self._q: queue.Queue[Any] = queue.Queue(1 if self._live else depth)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, args=(source,), daemon=True)
        self._t.start()

    def _latest(self, item: Any) -> None:
        """Put a live frame in place of the one waiting, if any (this thread alone puts)."""
        try:
            self._q.put_nowait(item)
            return
        except queue.Full:
            pass
        try:
            self._q.get_nowait()
            if self._skipped is not None:
                self._skipped["stale"] = self._skipped.get("stale", 0) + 1
        except queue.Empty:  # the consumer took it meanwhile
            pass
        self._q.put_nowait(item)

    def _run(self, it: Iterator[Any]) -> None:
        try:
            for item in it:
                if self._live:
                    if self._stop.is_set():
                        break
                    self._latest(item)
                    continue
                while not self._stop.is_set():
                    try:
                        self._q.put(item, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if self._stop.is_set():
                    break
            self._put(self._END)
        except BaseException as exc:  # handed to the consumer, raised there
            self._put(exc)
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()

    def _put(self, item: Any) -> None:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return
            except queue.Full:
                continue

    def __iter__(self) -> Iterator[Any]:
        handed = 0
        while self._limit is None or handed < self._limit:
            item = self._q.get()
            if item is self._END:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
            handed += 1

    def close(self) -> None:
        self._stop.set()
        self._t.join(timeout=5)
