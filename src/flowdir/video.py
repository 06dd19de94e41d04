"""Frames with true timestamps, and the streaming pipeline over them.

Sources yield :class:`Frame` objects in order, each with the time it was shown:

* video files through PyAV, ``t = pts × time_base`` (so Δt is right for
  variable frame rates too);
* image sequences (a folder or a glob), ``t = index / fps``;
* cameras and network streams (an integer index or an rtsp/http URL) through
  OpenCV's VideoCapture, ``t`` = wall-clock seconds since the first frame.

:func:`track` turns consecutive frames into one :class:`PairResult` per pair,
holding a bounded number of frames in memory whatever the length of the input.
"""

from __future__ import annotations

import collections
import glob as globlib
import math
import os
import queue
import re
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from . import circular, motion
from ._results import RowWriter, write_rows
from .field import FlowField, FlowStats, Region, grid_regions
from .motion import FlowdirError

__all__ = [
    "AlertTracker",
    "Expectation",
    "Frame",
    "PairResult",
    "SourceInfo",
    "StreamProblem",
    "VideoResult",
    "analyze_video",
    "open_source",
    "parse_expect",
    "replay",
    "summarize",
    "track",
]

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".webp")


# --- frames and sources -----------------------------------------------------------------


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

    def _frames(self) -> Iterator[tuple[int, float, Any]]:  # (index, t, raw)
        raise NotImplementedError

    def _convert(self, raw: Any) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:
        o = self.opts
        seen = kept = 0
        for index, t, raw in self._frames():
            if o.start is not None and t < o.start - 1e-9:
                continue
            aligned = seen % o.step == 0
            seen += 1
            if not aligned:
                continue
            yield Frame(index, t, *self._convert(raw))
            kept += 1
            if o.end is not None and t >= o.end - 1e-9:
                return  # this frame closed the last pair that starts before `end`
            if o.max_frames is not None and kept >= o.max_frames:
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
                w, h = opts.size(s.codec_context.width, s.codec_context.height)
                self.info = SourceInfo(str(self.path), "file", w, h, rate, dur, s.frames or None)
        except av.error.FFmpegError as exc:
            raise FlowdirError(
                f"{self.path}: not a video that can be read ({_av_message(exc)})"
            ) from None

    def _frames(self) -> Iterator[tuple[int, float, Any]]:
        import av

        w, h = self.info.width, self.info.height
        self._size = (w, h)
        container = av.open(str(self.path))
        try:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"  # frame threads: decoding keeps up with flow
            t0 = None
            start = self.opts.start
            if start:
                container.seek(int(start / stream.time_base), stream=stream, backward=True)
            index = -1
            last_t = None
            origin = stream.start_time or 0
            try:
                for frame in container.decode(stream):
                    index += 1
                    if frame.pts is None:
                        continue
                    t = float((frame.pts - origin) * stream.time_base)
                    if t0 is None and start:
                        # after a seek the index is unknown; count from the stream rate
                        rate = float(stream.average_rate or 0) or None
                        index = int(round(t * rate)) if rate else index
                    t0 = t
                    last_t = t
                    yield index, t, frame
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
                # FFmpeg stops quietly at a cut-off end: compare with what the file states
                raise StreamProblem(
                    last_t,
                    f"{self.path}: the video ends before its stated "
                    f"duration of {stated:.3f} s (truncated?)",
                )
        finally:
            container.close()

    def _convert(self, frame: Any) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
        w, h = self._size
        gray = frame.reformat(width=w, height=h, format="gray").to_ndarray()
        color = None
        if self.opts.color:
            color = frame.reformat(width=w, height=h, format="rgb24").to_ndarray()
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


class CameraSource(_Source):
    """A camera index or network stream through OpenCV, timed by the wall clock."""

    def __init__(self, spec: str | int, opts: _Options) -> None:
        self.opts = opts
        self.spec = spec
        self.cap = cv2.VideoCapture(spec)
        if not self.cap.isOpened():
            raise FlowdirError(f"{spec}: cannot open the camera or stream")
        w = int(self.cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        fps = self.cap.get(cv2.CAP_PROP_FPS) or None
        w, h = opts.size(w, h)
        self.info = SourceInfo(str(spec), "camera", w, h, fps, None, None)

    def _frames(self) -> Iterator[tuple[int, float, Any]]:
        t0 = None
        index = -1
        try:
            while True:
                ok, img = self.cap.read()
                now = time.monotonic()
                if not ok:
                    return
                t0 = now if t0 is None else t0
                index += 1
                yield index, now - t0, img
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


class _Prefetch:
    """Runs an iterator in a thread, a few items ahead (decoding beside the flow)."""

    _END = object()

    def __init__(self, it: Iterable[Any], depth: int = 4) -> None:
        self._q: queue.Queue[Any] = queue.Queue(depth)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, args=(iter(it),), daemon=True)
        self._t.start()

    def _run(self, it: Iterator[Any]) -> None:
        try:
            for item in it:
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
        while True:
            item = self._q.get()
            if item is self._END:
                return
            if isinstance(item, BaseException):
                raise item
            yield item

    def close(self) -> None:
        self._stop.set()
        self._t.join(timeout=5)


# --- expected direction and alerts -----------------------------------------------------------


@dataclass(frozen=True)
class Expectation:
    """The expected direction ``center ± tolerance`` (degrees, in the run's reference).

    An alert starts once the dominant direction stays more than ``tolerance`` away
    for ``min_duration`` seconds, and ends once it stays within
    ``tolerance − hysteresis`` for ``min_duration`` seconds.
    """

    center: float
    tolerance: float
    min_duration: float = 0.5
    hysteresis: float = 5.0

    def __post_init__(self) -> None:
        if not (0 < self.tolerance < 180):
            raise FlowdirError(
                f"expect: tolerance must be between 0° and 180°; got {self.tolerance}"
            )
        if not (0 <= self.hysteresis < self.tolerance):
            raise FlowdirError("expect: hysteresis must be ≥ 0° and below the tolerance")
        if not (self.min_duration >= 0 and math.isfinite(self.min_duration)):
            raise FlowdirError("expect: min_duration must be ≥ 0 seconds")

    @classmethod
    def parse(cls, text: str, **kwargs: Any) -> Expectation:
        """``"90±30"`` or ``"90+-30"`` or ``"90,30"``: centre and tolerance in degrees."""
        m = re.fullmatch(r"\s*(-?\d+(?:\.\d*)?)\s*(?:±|\+-|\+/-|,)\s*(\d+(?:\.\d*)?)\s*", text)
        if not m:
            raise FlowdirError(
                f"expect {text!r}: write the direction and tolerance as 90±30 "
                "(or 90+-30), in degrees of the chosen reference"
            )
        return cls(float(m.group(1)), float(m.group(2)), **kwargs)


def parse_expect(
    texts: Sequence[str], *, min_duration: float = 0.5, hysteresis: float = 5.0
) -> Expectation | dict[str, Expectation] | None:
    """``["90±30"]`` → one :class:`Expectation` for every scope; ``["left:90±30", …]``
    → one per named scope (``frame`` is the whole frame); ``[]`` → None."""
    if not texts:
        return None
    out: dict[str, Expectation] = {}
    for text in texts:
        scope, _, spec = text.rpartition(":") if ":" in text else ("", "", text)
        e = Expectation.parse(spec, min_duration=min_duration, hysteresis=hysteresis)
        if not scope:
            if len(texts) > 1:
                raise FlowdirError(
                    "--expect: give either one expectation for everything or NAME:90±30 per region"
                )
            return e
        out[scope.strip()] = e
    return out


@dataclass
class Event:
    """One alert: motion went against the expected direction from ``start`` to ``end``."""

    scope: str
    start: float
    end: float | None
    direction_deg: float
    speed: float
    max_deviation_deg: float
    pairs: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "scope": self.scope,
            "start": self.start,
            "end": self.end,
            "duration": None if self.end is None else self.end - self.start,
            "direction_deg": _num(self.direction_deg),
            "speed": _num(self.speed),
            "max_deviation_deg": _num(self.max_deviation_deg),
            "pairs": self.pairs,
        }


def _num(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


class AlertTracker:
    """Hysteresis state machine over a direction series, one per scope.

    Feed it each pair's time, dominant direction (NaN = nothing moves, which
    counts as not deviating) and speed, in order; it says whether an alert is on
    and collects the finished :class:`Event` s.
    """

    def __init__(self, expect: Expectation, scope: str = "frame", reference: str = "right-ccw"):
        self.expect = expect
        self.scope = scope
        self.reference = reference
        self.active = False
        self.events: list[Event] = []
        self._since: float | None = None  # when the present candidate change began
        self._samples: list[tuple[float, float, float]] = []  # (t, direction, speed) of the run

    def update(self, t: float, direction: float, speed: float) -> bool:
        e = self.expect
        deviation = (
            abs(float(motion.angle_difference(direction, e.center)))
            if math.isfinite(direction)
            else 0.0
        )
        outside = deviation > e.tolerance
        back = deviation <= e.tolerance - e.hysteresis
        if not self.active:
            if outside:
                self._since = t if self._since is None else self._since
                self._samples.append((t, direction, speed))
                if t - self._since >= e.min_duration - 1e-9:
                    self.active = True
                    self._start = self._since
                    self._since = None
            else:
                self._since = None
                self._samples.clear()
        else:
            self._samples.append((t, direction, speed))
            if back:
                self._since = t if self._since is None else self._since
                if t - self._since >= e.min_duration - 1e-9:
                    self._close(self._since)
            else:
                self._since = None
        return self.active

    def _close(self, end: float | None) -> None:
        inside = [s for s in self._samples if end is None or s[0] < end]
        dirs = np.array([s[1] for s in inside])
        speeds = np.array([s[2] for s in inside])
        mean = circular.mean_angle(dirs, reference=self.reference)
        dev = motion.angle_difference(dirs[np.isfinite(dirs)], self.expect.center)
        self.events.append(
            Event(
                self.scope,
                self._start,
                end,
                mean.direction,
                float(np.median(speeds)) if speeds.size else math.nan,
                float(np.max(np.abs(dev))) if np.size(dev) else math.nan,
                len(inside),
            )
        )
        self.active = False
        self._since = None
        self._samples.clear()

    def finish(self) -> list[Event]:
        """Close an alert still on at the end of the stream (its end stays open: None)."""
        if self.active:
            self._close(None)
        return self.events


# --- the pipeline --------------------------------------------------------------------


@dataclass
class PairResult:
    """Direction and speed for one pair of frames (and each region, if any).

    ``t`` is the time of the pair's first frame, ``dt`` the time to its second.
    ``stats`` holds the whole-frame statistics (with camera and object motion),
    ``regions`` the per-region ones by name; ``alerts`` the alert state by scope.
    """

    index: int
    t: float
    dt: float
    frame_index: int
    stats: FlowStats
    regions: dict[str, FlowStats]
    smoothed_direction: float
    alerts: dict[str, bool]
    flow: FlowField | None = field(default=None, repr=False)
    frames: tuple[Frame, Frame] | None = field(default=None, repr=False)

    def rows(self, *, m_per_px: float | None = None) -> list[dict[str, Any]]:
        """Flat rows: one for the frame, one per region (see docs/video.md for the schema)."""
        out = [_row(self, "frame", self.stats, m_per_px, self.smoothed_direction)]
        for name, s in self.regions.items():
            out.append(_row(self, name, s, m_per_px, math.nan))
        return out


ROW_COLUMNS = (
    "pair",
    "t",
    "dt",
    "frame",
    "scope",
    "reference",
    "direction_deg",
    "direction_smoothed_deg",
    "speed",
    "speed_p90",
    "speed_unit",
    "coherence",
    "moving_fraction",
    "valid_fraction",
    "noise_floor_px",
    "camera_dx",
    "camera_dy",
    "camera_direction_deg",
    "camera_speed",
    "camera_rotation_deg",
    "camera_scale",
    "object_direction_deg",
    "object_speed",
    "object_moving_fraction",
    "alert",
    "speed_m_s",
    "speed_km_h",
)


def _row(
    p: PairResult, scope: str, s: FlowStats, m_per_px: float | None, smoothed: float
) -> dict[str, Any]:
    cam, obj = s.camera, s.objects
    return {
        "pair": p.index,
        "t": p.t,
        "dt": p.dt,
        "frame": p.frame_index,
        "scope": scope,
        "reference": s.reference,
        "direction_deg": _num(s.dominant_direction),
        "direction_smoothed_deg": _num(smoothed),
        "speed": s.speed_median,
        "speed_p90": s.speed_p90,
        "speed_unit": s.speed_unit,
        "coherence": _num(s.coherence),
        "moving_fraction": s.moving_fraction,
        "valid_fraction": s.valid_fraction,
        "noise_floor_px": s.noise_floor,
        "camera_dx": None if cam is None else cam.dx,
        "camera_dy": None if cam is None else cam.dy,
        "camera_direction_deg": None if cam is None else _num(cam.direction),
        "camera_speed": None if cam is None else cam.speed,
        "camera_rotation_deg": None if cam is None else cam.rotation,
        "camera_scale": None if cam is None else cam.scale,
        "object_direction_deg": None if obj is None else _num(obj.dominant_direction),
        "object_speed": None if obj is None else obj.speed_median,
        "object_moving_fraction": None if obj is None else obj.moving_fraction,
        "alert": bool(p.alerts.get(scope, False)),
        "speed_m_s": None if m_per_px is None else s.speed_median * m_per_px,
        "speed_km_h": None if m_per_px is None else s.speed_median * m_per_px * 3.6,
    }


class _Smoother:
    """Causal circular moving mean over the last ``window`` pairs (0/1 = off)."""

    def __init__(self, window: int, reference: str) -> None:
        self.window = max(1, window)
        self.reference = reference
        self._hist: list[tuple[float, float]] = []

    def update(self, direction: float, weight: float) -> float:
        self._hist.append((direction, weight))
        del self._hist[: -self.window]
        d = np.array([h[0] for h in self._hist])
        w = np.array([h[1] for h in self._hist])
        return circular.mean_angle(d, weights=w, reference=self.reference).direction


class Temporal:
    """What a pair's row owes to the pairs before it: the smoothed direction and alerts.

    :func:`track` feeds it pair by pair; :func:`replay` feeds it stored rows, so rows
    computed in separate pieces (time chunks of one video) can be stitched and get
    exactly the values one pass over the whole video gives.
    """

    def __init__(
        self,
        expects: dict[str, Expectation],
        *,
        smooth: int = 5,
        reference: str = "right-ccw",
        compensate: bool = False,
    ) -> None:
        self.smoother = _Smoother(smooth, reference)
        self.trackers = {s: AlertTracker(e, s, reference) for s, e in expects.items()}
        self.compensate = compensate

    def update(
        self, t: float, values: dict[str, tuple[float, float, float, float | None, float | None]]
    ) -> tuple[float, dict[str, bool]]:
        """``values[scope] = (direction, speed, moving_fraction, object_direction,
        object_speed)``; returns the smoothed frame direction and each scope's alert."""
        d, spd, mov, _, _ = values["frame"]
        smoothed = self.smoother.update(d, spd * mov)
        alerts = {}
        for scope, tr in self.trackers.items():
            d, spd, _, od, ospd = values[scope]
            if self.compensate and od is not None:
                d, spd = od, ospd  # judged relative to the scene, camera motion removed
            alerts[scope] = tr.update(t, d, spd)
        return smoothed, alerts

    def events(self) -> list[Event]:
        evs = [e for tr in self.trackers.values() for e in tr.finish()]
        return sorted(evs, key=lambda e: (e.start, e.scope))


def _scope_values(s: FlowStats) -> tuple[float, float, float, float | None, float | None]:
    o = s.objects
    return (
        s.dominant_direction,
        s.speed_median,
        s.moving_fraction,
        None if o is None else o.dominant_direction,
        None if o is None else o.speed_median,
    )


def replay(
    rows: Sequence[dict[str, Any]],
    *,
    expect: Expectation | dict[str, Expectation] | None = None,
    smooth: int = 5,
    reference: str = "right-ccw",
    compensate: bool = False,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Recompute ``direction_smoothed_deg``, ``alert`` and the events from stored rows.

    ``rows`` are one video's rows in time order (as :meth:`PairResult.rows` gives
    them); the result is new rows and the events, as one :func:`analyze_video`
    pass would have given them.
    """
    out = [dict(r) for r in rows]
    scopes = list(dict.fromkeys(r["scope"] for r in out))
    temporal = Temporal(
        _expectations(expect, scopes), smooth=smooth, reference=reference, compensate=compensate
    )

    def nan(v: Any) -> float:
        return math.nan if v is None else float(v)

    i = 0
    while i < len(out):
        j = i
        while j < len(out) and out[j]["pair"] == out[i]["pair"] and out[j]["t"] == out[i]["t"]:
            j += 1
        group = out[i:j]
        values = {
            r["scope"]: (
                nan(r["direction_deg"]),
                float(r["speed"]),
                float(r["moving_fraction"]),
                None
                if r.get("object_direction_deg") is None and r.get("object_speed") is None
                else nan(r["object_direction_deg"]),
                None if r.get("object_speed") is None else float(r["object_speed"]),
            )
            for r in group
        }
        smoothed, alerts = temporal.update(float(group[0]["t"]), values)
        for r in group:
            if r["scope"] == "frame":
                r["direction_smoothed_deg"] = _num(smoothed)
            r["alert"] = bool(alerts.get(r["scope"], False))
        i = j
    return out, [e.to_dict() for e in temporal.events()]


def track(
    source: str | int | Path | _Source,
    *,
    method: str = "fast",
    reference: str = "right-ccw",
    regions: Sequence[Region] = (),
    grid: tuple[int, int] | None = None,
    expect: Expectation | dict[str, Expectation] | None = None,
    camera: str | None = "affine",
    noise_floor: float | None = None,
    compensate: bool = False,
    smooth: int = 5,
    stats_step: int | None = None,
    workers: int | None = None,
    keep_flow: bool = False,
    fps: float | None = None,
    start: float | None = None,
    end: float | None = None,
    step: int = 1,
    scale: float | None = None,
    max_frames: int | None = None,
    color: bool = False,
    problems: list[StreamProblem] | None = None,
    alert_trackers: dict[str, AlertTracker] | None = None,
    **params: Any,
) -> Iterator[PairResult]:
    """Direction and speed for each pair of consecutive frames of a video, streaming.

    Parameters
    ----------
    source : str, int, Path or an opened source
        See :func:`open_source`.
    method : str
        Flow method or preset (see ``flowdir methods``); ``params`` go to it.
    reference : str
        Reference for every direction (see :mod:`flowdir.motion`).
    regions : sequence of Region
        Also give statistics per region (pixel coordinates of the decoded frames).
    grid : (rows, cols), optional
        Also give statistics per grid cell (scopes ``r0c0`` …).
    expect : Expectation or {scope: Expectation}, optional
        Expected direction: one for the whole frame (scope ``"frame"``) and every
        region, or one per scope.
    camera : {"affine", "homography"} or None
        Fit the global (camera) motion and report object motion apart from it.
    compensate : bool
        Judge the expected direction on the object motion (camera motion removed)
        instead of the raw motion: for a moving camera. With a still camera and
        motion filling the frame (a river), leave it off: the fit would take the
        motion for a camera pan.
    noise_floor : float, optional
        Still below this displacement (px); default chosen per pair from the flow.
    smooth : int
        Pairs in the causal circular moving mean of the direction (1 = off).
    stats_step : int, optional
        Statistics use every ``stats_step``-th pixel in each direction (default:
        about ``STATS_SAMPLES`` samples); the flow itself is computed in full.
    workers : int, optional
        Pairs computed at once (default: one per core).
    keep_flow : bool
        Attach each pair's FlowField and frames to its result (annotated video).
    fps, start, end, step, scale, max_frames, color
        See :func:`open_source`.
    problems : list, optional
        Receives a :class:`StreamProblem` if the source breaks off mid-stream; the
        results up to there have been yielded. Without it the problem is raised.
    alert_trackers : dict, optional
        Receives the :class:`AlertTracker` of each scope, to read events after.

    Yields
    ------
    PairResult
    """
    from .estimators import estimate

    src = (
        source
        if isinstance(source, _Source)
        else open_source(
            source,
            fps=fps,
            start=start,
            end=end,
            step=step,
            scale=scale,
            max_frames=max_frames,
            color=color or keep_flow,
        )
    )
    shape = (src.info.height, src.info.width)
    regs = list(regions) + (grid_regions(shape, *grid) if grid else [])
    names = [r.name or r.label for r in regs]
    if len(set(names)) != len(names) or "frame" in names:
        raise FlowdirError(
            "regions need distinct names, and 'frame' is reserved for the whole frame"
        )
    if stats_step is None:
        stats_step = max(1, math.ceil(math.sqrt(shape[0] * shape[1] / STATS_SAMPLES)))
    for r in regs:
        r.mask(shape)  # a region outside the frame is an error now, not at the first pair
    named = dict(zip(names, regs, strict=True))
    temporal = Temporal(
        _expectations(expect, ["frame", *names]),
        smooth=smooth,
        reference=reference,
        compensate=compensate,
    )
    if alert_trackers is not None:
        alert_trackers.update(temporal.trackers)

    def analyse(flow: FlowField) -> tuple[FlowStats, dict[str, FlowStats]]:
        stats = flow.statistics(
            reference=reference, noise_floor=noise_floor, camera=camera, sample=stats_step
        )
        per_region = {
            n: flow.statistics(
                reference=reference, noise_floor=stats.noise_floor, region=r, sample=stats_step
            )
            for n, r in named.items()
        }
        return stats, per_region

    def finish(job: tuple[Any, ...]) -> PairResult:
        index, prev, cur, fut = job
        flow, (stats, per_region) = fut.result()
        values = {"frame": _scope_values(stats)}
        values.update((n, _scope_values(st)) for n, st in per_region.items())
        smoothed, alerts = temporal.update(prev.t, values)
        return PairResult(
            index,
            prev.t,
            cur.t - prev.t,
            prev.index,
            stats,
            per_region,
            smoothed,
            alerts,
            flow if keep_flow else None,
            (prev, cur) if keep_flow else None,
        )

    # Decoding runs in a thread a few frames ahead; `workers` pairs are in flight at
    # once, each computing its flow and statistics in a pool thread (OpenCV and numpy
    # release the GIL). OpenCV's own threads split one small DIS problem poorly, so
    # whole pairs side by side use the cores better; results are taken in order.
    n_workers = max(1, int(workers if workers is not None else (os.cpu_count() or 1)))

    def solve(prev: Frame, cur: Frame) -> tuple[FlowField, tuple[FlowStats, dict]]:
        flow = estimate(prev.gray, cur.gray, method=method, dt=cur.t - prev.t, **params)
        return flow, analyse(flow)

    frames = _Prefetch(src)
    pool = ThreadPoolExecutor(n_workers, thread_name_prefix="flowdir-pair")
    cv_threads = cv2.getNumThreads()
    if n_workers > 1:
        cv2.setNumThreads(1)  # restored below; whole pairs side by side use the cores
    in_flight: collections.deque[tuple[int, Frame, Frame, Any]] = collections.deque()
    pair = 0
    try:
        it = iter(frames)
        prev = next(it, None)
        if prev is None:
            raise FlowdirError(f"{src.info.name}: no frames in the chosen range")
        for cur in it:
            if not cur.t > prev.t:  # a repeated timestamp adds no time: skip the frame
                continue
            in_flight.append((pair, prev, cur, pool.submit(solve, prev, cur)))
            if len(in_flight) > n_workers:
                yield finish(in_flight.popleft())
            pair += 1
            prev = cur
        while in_flight:
            yield finish(in_flight.popleft())
    except StreamProblem as exc:
        while in_flight:
            yield finish(in_flight.popleft())
        if problems is None:
            raise
        problems.append(exc)
    finally:
        frames.close()
        pool.shutdown(wait=True, cancel_futures=True)
        cv2.setNumThreads(cv_threads)


def keep_freed_memory() -> bool:
    """Let glibc keep freed buffers for reuse instead of handing them back to the kernel.

    Each pair allocates and frees a few multi-MB arrays (flow, resized flow, masks).
    By default glibc returns such memory to the kernel on free (mmap'd chunks, trimmed
    thread-arena heaps), and the next pair page-faults it in again: on a 300-frame
    640×480 clip that was 0.5–0.8 s of system time out of 3.9 s. Fixing the mmap
    threshold at 32 MiB and the trim threshold at 256 MiB makes ``flowdir video`` ≈8%
    faster (``bench/video_bench.py``) for 2–8% more peak memory (``bench/video_memory.py``:
    313 vs 306 MB on 10 minutes of 1080p, 294 vs 272 MB on 10 s). It is process-wide,
    so the CLI and the batch workers call it; a program embedding flowdir may too.
    Returns False where the C library is not glibc.
    """
    import ctypes
    import ctypes.util

    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3  # <malloc.h>
    return bool(mallopt(m_mmap_threshold, 32 << 20)) and bool(mallopt(m_trim_threshold, 256 << 20))


#: Statistics are taken on a regular subsample of about this many pixels (the flow
#: itself stays full size): medians and circular means of 25 000 samples are as
#: good as of millions, at a fraction of the time.
STATS_SAMPLES = 25_000


def _expectations(expect: Any, scopes: list[str]) -> dict[str, Expectation]:
    if expect is None:
        return {}
    if isinstance(expect, Expectation):
        return dict.fromkeys(scopes, expect)
    unknown = set(expect) - set(scopes)
    if unknown:
        raise FlowdirError(
            f"expect names unknown region(s): {', '.join(sorted(unknown))}; "
            f"known: {', '.join(scopes)}"
        )
    return dict(expect)


ProgressFn = Callable[[int, int | None], None]


# --- the whole job -----------------------------------------------------------------------


@dataclass
class VideoResult:
    """What :func:`analyze_video` returns.

    ``summary`` is JSON-ready (see :func:`summarize`); ``rows`` the per-pair rows
    (empty with ``keep_rows=False``); ``events`` the alerts as dicts; ``problem``
    the message of a mid-stream failure (results before it are kept).
    """

    summary: dict[str, Any]
    rows: list[dict[str, Any]]
    events: list[dict[str, Any]]
    problem: str | None = None


_MS = Fraction(1, 1000)  # millisecond timestamps


class _AnnotatedWriter:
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


def summarize(
    t: Sequence[float],
    dt: Sequence[float],
    direction: Sequence[float],
    speed: Sequence[float],
    *,
    reference: str,
    speed_unit: str,
    events: Sequence[Event] = (),
) -> dict[str, Any]:
    """The whole clip's direction summary from its per-pair series.

    The dominant direction is the circular mean over time (each moving pair
    weighted by its dt); ``coherence`` is that mean's resultant length (1 = it
    always moved the same way); ``sectors`` the share of moving time per 8-point
    compass sector (N = up on screen).
    """
    t_ = np.asarray(t, float)
    dt_ = np.asarray(dt, float)
    d_ = np.asarray(direction, float)
    s_ = np.asarray(speed, float)
    moving = np.isfinite(d_)
    mean = circular.mean_angle(d_, weights=dt_, reference=reference)
    names = motion.compass(d_[moving], reference=reference)
    moving_time = float(dt_[moving].sum())
    sectors = {n: 0.0 for n in ("N", "NE", "E", "SE", "S", "SW", "W", "NW")}
    for n, w in zip(np.atleast_1d(names), dt_[moving], strict=True):
        sectors[str(n)] += float(w) / moving_time if moving_time > 0 else 0.0
    return {
        "pairs": int(t_.size),
        "duration_s": float(t_[-1] + dt_[-1] - t_[0]) if t_.size else 0.0,
        "dominant_direction_deg": _num(mean.direction),
        "compass": motion.compass(mean.direction, reference=reference) if t_.size else "",
        "coherence": _num(mean.coherence) if moving.any() else None,
        "speed": float(np.median(s_)) if s_.size else 0.0,
        "speed_p90": float(np.percentile(s_, 90)) if s_.size else 0.0,
        "speed_unit": speed_unit,
        "moving_share": float(moving_time / dt_.sum()) if dt_.size and dt_.sum() > 0 else 0.0,
        "sectors": sectors,
        "alerts": len(events),
        "reference": reference,
    }


def analyze_video(
    source: str | int | Path,
    *,
    out: str | Path | None = None,
    events: str | Path | None = None,
    annotate: str | Path | None = None,
    plot: str | Path | None = None,
    m_per_px: float | None = None,
    keep_rows: bool = True,
    progress: ProgressFn | None = None,
    cancel: threading.Event | None = None,
    **options: Any,
) -> VideoResult:
    """Analyse a whole video: per-pair rows, alerts, a summary, files.

    Parameters
    ----------
    source : str, int or Path
        See :func:`open_source`.
    out : path, optional
        Per-pair rows as ``.csv``, ``.jsonl`` or ``.parquet`` (written as they come).
    events : path, optional
        Alerts as ``.csv``, ``.jsonl`` or ``.parquet``.
    annotate : path, optional
        A video (``.mp4``) with arrows and a compass drawn on every pair's first frame.
    plot : path, optional
        A PNG timeline of direction and speed with alerts shaded.
    m_per_px : float, optional
        Metres per pixel: adds m/s and km/h to the rows.
    keep_rows : bool
        Keep every row in memory for ``VideoResult.rows`` (off for very long inputs
        when only files are wanted; memory then stays bounded).
    progress : callable, optional
        ``progress(pairs_done, pairs_expected_or_None)`` after each pair.
    cancel : threading.Event, optional
        Set it to stop early; what was computed is kept (``summary["stopped"]``).
    **options
        Passed to :func:`track` (method, reference, regions, grid, expect, camera,
        noise_floor, smooth, fps, start, end, step, scale, max_frames, params).

    Returns
    -------
    VideoResult
        Ctrl-C also stops early and returns what was computed, with
        ``summary["stopped"] = "interrupted"``.
    """
    if m_per_px is not None and not (m_per_px > 0 and math.isfinite(m_per_px)):
        raise FlowdirError(f"scale must be > 0 metres per pixel; got {m_per_px!r}")
    reference = options.get("reference", "right-ccw")
    src = open_source(
        source,
        **{
            k: options.pop(k)
            for k in ("fps", "start", "end", "step", "scale", "max_frames")
            if k in options
        },
        color=annotate is not None,
    )
    expected = src.info.frames
    if expected is not None:
        step = src.opts.step
        expected = max(0, (expected - 1) // step)
    meta = {
        "flowdir.reference": reference,
        "flowdir.source": src.info.name,
        "flowdir.method": str(options.get("method", "fast")),
    }
    writer = RowWriter(out, ROW_COLUMNS, metadata=meta) if out else None
    annot = None
    rows: list[dict[str, Any]] = []
    series: dict[str, list[float]] = {"t": [], "dt": [], "d": [], "s": [], "sm": []}
    problems: list[StreamProblem] = []
    trackers: dict[str, AlertTracker] = {}
    stopped = None
    unit = "px/s"
    t_start = time.perf_counter()
    try:
        for p in track(
            src,
            keep_flow=annotate is not None,
            problems=problems,
            alert_trackers=trackers,
            **options,
        ):
            prow = p.rows(m_per_px=m_per_px)
            if writer is not None:
                writer.write(prow)
            if keep_rows:
                rows.extend(prow)
            series["t"].append(p.t)
            series["dt"].append(p.dt)
            series["d"].append(p.stats.dominant_direction)
            series["s"].append(p.stats.speed_median)
            series["sm"].append(p.smoothed_direction)
            unit = p.stats.speed_unit
            if annotate is not None and p.frames is not None and p.flow is not None:
                if annot is None:
                    annot = _AnnotatedWriter(
                        Path(annotate), src.info.width, src.info.height, src.info.fps
                    )
                from . import viz

                img = viz.annotate_frame(
                    p.frames[0].color, p.flow, p.stats, t=p.t, alert=p.alerts.get("frame", False)
                )
                annot.write(img, p.t)
            if progress is not None:
                progress(p.index + 1, expected)
            if cancel is not None and cancel.is_set():
                stopped = "cancelled"
                break
    except KeyboardInterrupt:
        stopped = "interrupted"
    finally:
        if writer is not None:
            writer.close()
        if annot is not None:
            annot.close()
    elapsed = time.perf_counter() - t_start
    evs = sorted(
        (e for tr in trackers.values() for e in tr.finish()), key=lambda e: (e.start, e.scope)
    )
    ev_dicts = [e.to_dict() for e in evs]
    if events is not None:
        write_rows(events, ev_dicts, columns=EVENT_COLUMNS)
    summary = summarize(
        series["t"],
        series["dt"],
        series["d"],
        series["s"],
        reference=reference,
        speed_unit=unit,
        events=[e for e in evs if e.scope == "frame"],
    )
    summary["alerts"] = len(evs)
    summary.update(
        {
            "source": src.info.name,
            "method": options.get("method", "fast"),
            "fps_processed": len(series["t"]) / elapsed if elapsed > 0 else None,
            "seconds": elapsed,
            "stopped": stopped,
            "problem": str(problems[0]) if problems else None,
        }
    )
    if m_per_px is not None:
        summary["speed_m_s"] = summary["speed"] * m_per_px
        summary["speed_km_h"] = summary["speed"] * m_per_px * 3.6
    if plot is not None and series["t"]:
        from . import viz

        viz.timeline(
            rows if keep_rows else _series_rows(series, reference, unit),
            events=ev_dicts,
            path=plot,
            title=src.info.name,
        )
    return VideoResult(summary, rows, ev_dicts, str(problems[0]) if problems else None)


EVENT_COLUMNS = (
    "scope",
    "start",
    "end",
    "duration",
    "direction_deg",
    "speed",
    "max_deviation_deg",
    "pairs",
)


def _series_rows(series: dict[str, list[float]], reference: str, unit: str) -> list[dict]:
    return [
        {
            "t": t,
            "direction_deg": _num(d),
            "direction_smoothed_deg": _num(sm),
            "speed": s,
            "scope": "frame",
            "reference": reference,
            "speed_unit": unit,
        }
        for t, d, s, sm in zip(series["t"], series["d"], series["s"], series["sm"], strict=True)
    ]
