"""Camera source: frames timed by their capture, the newest frame kept when behind.

A fake ``cv2.VideoCapture`` (as in bench/live_bench.py) captures frames at known
times k / fps, keeps them in driver buffers, and stamps each with its capture time
(``CAP_PROP_POS_MSEC``, as V4L2 does); the truth is those capture times.
"""

from __future__ import annotations

import time
from typing import Any

import cv2
import numpy as np
import pytest
from _clips import moving_texture

from flowdir.video import analyze_video, sources
from flowdir.video.sources import _Prefetch, open_source


class FakeCamera:
    """Frames captured at t0 + k / fps, ``buffers`` driver buffers (a capture with all
    of them full is lost), ``read()`` gives the oldest waiting frame or waits for one.

    ``clock``: what ``CAP_PROP_POS_MSEC`` gives: "capture" (the frame's capture time in
    ms), "zero" (a backend without one) or "stuck" (capture times up to frame 5, then
    that time again).
    """

    def __init__(
        self, frames: list[np.ndarray], fps: float, buffers: int = 4, clock: str = "capture"
    ) -> None:
        self.frames, self.fps, self.buffers, self.clock = frames, fps, buffers, clock
        self.t0: float | None = None
        self.next = 0
        self.waiting: list[int] = []
        self.read_k: list[int] = []  # the capture number of each frame read, in order
        self.buffersize: float | None = None

    def isOpened(self) -> bool:  # OpenCV's name
        return True

    def set(self, prop: int, value: float) -> bool:
        if prop == cv2.CAP_PROP_BUFFERSIZE:
            self.buffersize = value
            self.buffers = int(value)
            return True
        return False

    def capture_time(self, k: int) -> float:
        assert self.t0 is not None
        return self.t0 + k / self.fps

    def get(self, prop: int) -> float:
        if prop == cv2.CAP_PROP_POS_MSEC:
            if not self.read_k or self.clock == "zero":
                return 0.0
            k = self.read_k[-1] if self.clock == "capture" else min(self.read_k[-1], 5)
            return self.capture_time(k) * 1e3
        h, w = self.frames[0].shape[:2]
        return {cv2.CAP_PROP_FRAME_WIDTH: w, cv2.CAP_PROP_FRAME_HEIGHT: h}.get(
            prop, self.fps if prop == cv2.CAP_PROP_FPS else 0.0
        )

    def _capture_until(self, now: float) -> None:
        while self.next < len(self.frames) and self.capture_time(self.next) <= now:
            if len(self.waiting) < self.buffers:
                self.waiting.append(self.next)
            self.next += 1

    def read(self) -> tuple[bool, Any]:
        if self.t0 is None:
            self.t0 = time.monotonic()
        self._capture_until(time.monotonic())
        if not self.waiting:
            if self.next >= len(self.frames):
                return False, None
            time.sleep(max(0.0, self.capture_time(self.next) - time.monotonic()))
            self._capture_until(max(time.monotonic(), self.capture_time(self.next)))
        k = self.waiting.pop(0)
        self.read_k.append(k)
        return True, self.frames[k]

    def release(self) -> None:
        pass


@pytest.fixture
def camera(monkeypatch):
    """Make a fake camera the one ``open_source(0)`` opens."""

    def make(frames: list[np.ndarray], fps: float, **kw: Any) -> FakeCamera:
        cam = FakeCamera(frames, fps, **kw)
        monkeypatch.setattr(sources, "_quiet_capture", lambda spec: cam)
        return cam

    return make


def gray_frames(n: int, shape: tuple[int, int] = (48, 64)) -> list[np.ndarray]:
    return [np.full(shape, k % 256, np.uint8) for k in range(n)]


def test_times_are_capture_times_when_read_back_to_back(camera) -> None:
    """Frames that waited in the buffers are read at once: Δt is still the capture spacing."""
    fps = 100.0
    cam = camera(gray_frames(24), fps)
    src = open_source(0)
    assert cam.buffersize == 1 and src.buffer_size_set
    cam.buffers = 4  # a driver that keeps its 4 buffers anyway
    it = iter(src)
    got = [next(it)]
    time.sleep(0.06)  # 6 captures go by; 4 wait in the buffers and are read back to back
    got += list(it)
    assert src.info.clock == "capture"
    assert len(got) == len(cam.read_k)
    t = np.array([f.t for f in got])
    truth = (np.array(cam.read_k) - cam.read_k[0]) / fps
    np.testing.assert_allclose(t, truth, atol=1e-9)
    assert np.diff(cam.read_k).max() > 1  # frames were lost while nothing read: Δt says so


@pytest.mark.parametrize("clock", ["zero", "stuck"])
def test_read_time_where_the_backend_gives_no_capture_time(camera, clock) -> None:
    fps = 100.0
    cam = camera(gray_frames(15), fps, clock=clock)
    src = open_source(0)
    got = list(src)
    assert src.info.clock == "read"
    t = np.array([f.t for f in got])
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    if clock == "stuck":  # capture times while they increased, read times on from there
        k = np.array(cam.read_k)
        m = int(np.sum(k <= 5))  # frames read with their own capture time
        np.testing.assert_allclose(t[:m], (k[:m] - k[0]) / fps)
    # read times follow the captures (each read a little after its capture)
    span = (cam.read_k[-1] - cam.read_k[0]) / fps
    assert abs((t[-1] - t[0]) - span) < 0.1


def test_slow_consumer_gets_the_newest_frame(camera) -> None:
    """Behind the camera, the prefetch keeps only the newest frame: bounded lag, drops counted."""
    n, fps = 60, 100.0
    cam = camera(gray_frames(n), fps)
    src = open_source(0)
    lag = []  # frames read by the source when a frame is taken, beyond that frame
    taken = []
    for f in _Prefetch(src):
        lag.append(len(cam.read_k) - 1 - f.index)
        taken.append(f.index)
        time.sleep(0.05)  # a consumer 5 times slower than the camera
    # in order, and the last frame read at the end (the driver may have lost later ones)
    assert taken == sorted(taken) and taken[-1] == len(cam.read_k) - 1
    assert len(taken) < n // 2
    assert src.skipped["stale"] == len(cam.read_k) - len(taken)
    # at most the frame the source is converting is newer; a slow consumer of a file
    # source would be ~4 frames behind per frame taken, without bound
    assert float(np.median(lag)) <= 2


def test_file_source_keeps_every_frame_for_a_slow_consumer(tmp_path) -> None:
    for k in range(12):
        cv2.imwrite(str(tmp_path / f"f{k:02d}.png"), np.full((16, 16), 20 * k, np.uint8))
    src = open_source(tmp_path, fps=10.0)
    taken = []
    for f in _Prefetch(src):
        taken.append(f.index)
        time.sleep(0.01)
    assert taken == list(range(12))
    assert src.skipped.get("stale", 0) == 0


def test_speed_is_right_when_frames_are_dropped(camera) -> None:
    """A texture moving 2 px per captured frame at 30 fps: 60 px/s whatever was dropped."""
    fps, n = 30.0, 24
    pos = [(2.0 * k, 0.0) for k in range(n)]
    gray = [np.clip(np.rint(g), 0, 255).astype(np.uint8) for g in moving_texture((96, 128), pos)]
    cam = camera([cv2.cvtColor(g, cv2.COLOR_GRAY2BGR) for g in gray], fps)
    res = analyze_video(0, method="balanced", keep_rows=True)
    rows = [r for r in res.rows if r["scope"] == "frame"]
    assert res.summary["frames_skipped"].get("repeated_timestamp", 0) == 0
    k = np.array(cam.read_k)
    first = np.array([r["frame"] for r in rows])
    dt = np.array([r["dt"] for r in rows])
    # each pair's Δt is its frames' capture spacing (the last pair's second frame is the
    # last one read)
    second = np.append(first[1:], len(k) - 1)
    np.testing.assert_allclose(dt, (k[second] - k[first]) / fps, atol=1e-9)
    np.testing.assert_allclose(res.summary["speed"], 2.0 * fps, rtol=0.02)


def test_max_frames_counts_the_frames_processed(camera) -> None:
    """Stale frames dropped by a slow consumer do not use up ``max_frames``."""
    cam = camera(gray_frames(80), 100.0)
    src = open_source(0, max_frames=6)
    pre = _Prefetch(src)
    taken = []
    for f in pre:
        taken.append(f.index)
        time.sleep(0.05)
    pre.close()
    assert len(taken) == 6 and taken == sorted(taken)
    assert src.skipped["stale"] > 0 and len(cam.read_k) > 6
