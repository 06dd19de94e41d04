"""Live camera: is a paced 640×480, 30 fps camera processed in real time by ``fast``?

The camera is a fake ``cv2.VideoCapture`` put where :class:`flowdir.video.sources.CameraSource`
opens one, so the run is what ``flowdir video 0 --method fast [--annotate preview.mp4]``
does (``analyze_video`` on camera 0, the same options; rows kept, to read their Δt),
from the camera source's wall-clock timestamps and prefetch thread to the encoder.

The fake camera captures synthetic frames (a textured disc going back and forth over a
textured background, rendered before the run) at their wall-clock times k / fps, and
delivers them as OpenCV's V4L2 backend does: the driver has ``--buffers`` buffers (4, as
OpenCV asks for); a frame captured while every buffer holds an unread frame is dropped,
and a late reader gets the oldest frames waiting (so lag builds up to the buffers, then
frames are lost). ``read()`` waits for the next capture when nothing is waiting.
``get(CAP_PROP_POS_MSEC)`` is the capture time of the frame last read, in ms of
``time.monotonic`` (V4L2's buffer timestamp; ``--no-capture-clock``: 0, a backend
without one), and ``set(CAP_PROP_BUFFERSIZE, n)`` gives the driver n buffers, as
V4L2 does (``--ignore-buffersize``: refused, a backend that cannot).

Per run it reports: pairs/s achieved over the camera's time, frames dropped by the
driver and by the camera source (``stale``: a newer frame came before it was taken),
the error of each pair's Δt against the capture times of its two frames (a source that
stamps a frame when it reads it gives Δt ≈ 0 to frames read back to back out of the
driver's buffers, where 33 ms or more went by), the lag of each pair (the time its result, drawn
and queued for the encoder when annotating, is out, minus the capture time of the
pair's second frame: median, 95th percentile, max, and the median over the last
quarter against the first, to see it grow), and the process CPU per pair with the
pairs/s two cores could give at that CPU (``2 / CPU per pair``, a ceiling independent
of the wall clock). The same camera
unpaced (each read returns the next frame at once, nothing dropped) is run in the same
process as the baseline: its pairs/s over the target rate is the headroom. The machine is
shared: the load average is printed beside the table.

A ``--fps`` above what the machine does unpaced (60 on two shared cores) shows a
consumer that is behind: the lag must stay bounded and Δt right.

Run:  .venv/bin/python bench/live_bench.py [--seconds 20] [--fps 30] [--method fast]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from flowdir.evaluate import Scene, Texture
from flowdir.video import analyze_video, keep_freed_memory, sources

W, H = 640, 480


def render(frames: int, speed: float = 4.0) -> list[np.ndarray]:
    """BGR frames of a disc going right then back left, a loop without a jump."""
    half = frames // 2
    fg, bg = Texture.random(21, mean=140.0), Texture.random(22, mean=110.0)
    scene = Scene((H, W), fg, bg, (speed, 0.0), (0.0, 0.0), radius=70.0, center=(150.0, 240.0))
    out = []
    for k in range(half):
        g = np.clip(np.rint(scene.frame(k)), 0, 255).astype(np.uint8)
        out.append(cv2.cvtColor(g, cv2.COLOR_GRAY2BGR))
    return out + out[::-1]


class FakeCamera:
    """A ``cv2.VideoCapture`` stand-in: frames captured at k / fps from the first read,
    kept in ``buffers`` driver buffers (newest dropped when all hold unread frames)."""

    def __init__(
        self,
        frames: list[np.ndarray],
        fps: float,
        count: int,
        buffers: int,
        paced: bool,
        clock: bool = True,
        buffersize: bool = True,
    ) -> None:
        self.frames, self.fps, self.count, self.paced = frames, fps, count, paced
        self.buffers, self.clock, self.buffersize = buffers, clock, buffersize
        self.t0: float | None = None
        self.next = 0  # the next frame the sensor captures
        self.waiting: list[int] = []  # captured, not read, oldest first
        self.dropped = 0
        self.delivered: list[float] = []  # capture time of each frame read, in order

    def isOpened(self) -> bool:  # OpenCV's name
        return True

    def get(self, prop: int) -> float:
        if prop == cv2.CAP_PROP_POS_MSEC:
            return self.delivered[-1] * 1e3 if self.clock and self.delivered else 0.0
        return {cv2.CAP_PROP_FRAME_WIDTH: W, cv2.CAP_PROP_FRAME_HEIGHT: H}.get(
            prop, self.fps if prop == cv2.CAP_PROP_FPS else 0.0
        )

    def set(self, prop: int, value: float) -> bool:
        if prop == cv2.CAP_PROP_BUFFERSIZE and self.buffersize and value >= 1:
            self.buffers = int(value)
            return True
        return False

    def _capture_until(self, now: float) -> None:
        assert self.t0 is not None
        while self.next < self.count and self.t0 + self.next / self.fps <= now:
            if len(self.waiting) < self.buffers:
                self.waiting.append(self.next)
            else:
                self.dropped += 1
            self.next += 1

    def read(self) -> tuple[bool, Any]:
        if self.t0 is None:
            self.t0 = time.monotonic()
        if not self.paced:
            if self.next >= self.count:
                return False, None
            k, self.next = self.next, self.next + 1
            self.delivered.append(time.monotonic())
            return True, self.frames[k % len(self.frames)]
        self._capture_until(time.monotonic())
        if not self.waiting:
            if self.next >= self.count:
                return False, None
            time.sleep(max(0.0, self.t0 + self.next / self.fps - time.monotonic()))
            self._capture_until(max(time.monotonic(), self.t0 + self.next / self.fps))
        k = self.waiting.pop(0)
        self.delivered.append(self.t0 + k / self.fps)
        return True, self.frames[k % len(self.frames)]

    def release(self) -> None:
        pass


def run(
    frames: list[np.ndarray],
    *,
    fps: float,
    seconds: float,
    buffers: int,
    paced: bool,
    method: str,
    annotate: Path | None,
    clock: bool = True,
    buffersize: bool = True,
) -> dict[str, float]:
    cam = FakeCamera(frames, fps, int(round(seconds * fps)), buffers, paced, clock, buffersize)
    out_at: list[float] = []
    opened, live = sources._quiet_capture, sources.CameraSource.live
    sources._quiet_capture = lambda spec: cam  # CameraSource opens this one
    # unpaced, every frame is waiting at once: the baseline processes them all, as a
    # file is, rather than keep the newest of frames that were never late
    sources.CameraSource.live = paced
    try:
        c0 = time.process_time()
        res = analyze_video(
            0,
            method=method,
            annotate=annotate,
            progress=lambda done, total: out_at.append(time.monotonic()),
        )
        cpu = time.process_time() - c0
    finally:
        sources._quiet_capture, sources.CameraSource.live = opened, live
    rows = [r for r in res.rows if r["scope"] == "frame"]
    # a pair's second frame is the next pair's first (the source's frame index counts
    # every frame read, also those dropped as stale): the last pair, with no next, is left out
    first = [r["frame"] for r in rows]
    n = min(len(out_at), len(rows)) - 1
    second = first[1 : n + 1]
    lag = [out_at[i] - cam.delivered[second[i]] for i in range(n)]
    end = cam.delivered[second[-1]] if paced else out_at[n - 1]
    span = end - cam.delivered[first[0]]
    # each pair's Δt against the capture times of its two frames
    at = np.asarray(cam.delivered)
    true_dt = at[second] - at[first[:n]]
    dts = np.array([r["dt"] for r in rows[:n]])
    dt_err = np.abs(dts - true_dt) * 1e3 if paced else np.zeros(1)
    q = max(1, n // 4)
    return {
        "pairs": n,
        "pairs_s": n / span,
        "dropped": cam.dropped,
        "stale": res.summary["frames_skipped"].get("stale", 0),
        "lag_med": statistics.median(lag),
        "lag_p95": float(np.percentile(lag, 95)),
        "lag_max": max(lag),
        "lag_first": statistics.median(lag[:q]),
        "lag_last": statistics.median(lag[-q:]),
        "dt_err_med": float(np.median(dt_err)),
        "dt_err_max": float(dt_err.max()),
        "cpu_ms": cpu / n * 1e3,
        "ceiling": 2.0 / (cpu / n),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="camera time per run")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--buffers", type=int, default=4, help="driver buffers (OpenCV V4L2: 4)")
    ap.add_argument("--method", default="fast")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--no-capture-clock", action="store_true", help="POS_MSEC gives 0")
    ap.add_argument("--ignore-buffersize", action="store_true", help="BUFFERSIZE refused")
    args = ap.parse_args()
    cam_kw = {"clock": not args.no_capture_clock, "buffersize": not args.ignore_buffersize}
    keep_freed_memory()  # as the CLI does
    frames = render(90)
    work = Path(tempfile.mkdtemp(prefix="flowdir-live-"))
    preview = work / "preview.mp4"
    runs = {
        "unpaced (baseline: as fast as it goes)": (False, None),
        "unpaced, annotated": (False, preview),
        f"paced {args.fps:g} fps": (True, None),
        f"paced {args.fps:g} fps, annotated preview": (True, preview),
    }
    rows: dict[str, list[dict[str, float]]] = {k: [] for k in runs}
    run(frames, fps=args.fps, seconds=2, buffers=args.buffers, paced=False,
        method=args.method, annotate=preview, **cam_kw)  # fmt: skip  # warm imports, caches
    for _ in range(args.repeats):
        for k, (paced, ann) in runs.items():
            r = run(frames, fps=args.fps, seconds=args.seconds, buffers=args.buffers,
                    paced=paced, method=args.method, annotate=ann, **cam_kw)  # fmt: skip
            rows[k].append(r)
    load = os.getloadavg()
    print(
        f"\n## live camera {W}×{H} at {args.fps:g} fps, --method {args.method}, "
        f"{args.seconds:g} s per run, {args.buffers} driver buffers"
        f"{'' if args.ignore_buffersize else ' (BUFFERSIZE honoured)'}, capture clock "
        f"{'off' if args.no_capture_clock else 'on'}, {os.cpu_count()} cores "
        f"(load average {load[0]:.2f} {load[1]:.2f})\n"
    )
    print(
        "| run | pairs | pairs/s | dropped by driver / source | lag median s | lag p95 s "
        "| lag max s | lag first ¼ → last ¼ s | Δt error median / max ms | CPU ms/pair "
        "| 2 cores / CPU, pairs/s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for k, rs in rows.items():
        for r in rs:
            lagged = k.startswith("paced")
            lag = (
                f"{r['lag_med']:.3f} | {r['lag_p95']:.3f} | {r['lag_max']:.3f} | "
                f"{r['lag_first']:.3f} → {r['lag_last']:.3f} | "
                f"{r['dt_err_med']:.1f} / {r['dt_err_max']:.1f}"
                if lagged
                else " | | | | "
            )
            print(
                f"| {k} | {r['pairs']} | {r['pairs_s']:.1f} | {r['dropped']} / {r['stale']} "
                f"| {lag} "
                f"| {r['cpu_ms']:.1f} | {r['ceiling']:.0f} |"
            )
    base = statistics.median(r["pairs_s"] for r in rows["unpaced (baseline: as fast as it goes)"])
    ann = statistics.median(r["pairs_s"] for r in rows["unpaced, annotated"])
    print(
        f"\nheadroom over {args.fps:g} fps (unpaced pairs/s / fps): {base / args.fps:.2f}×, "
        f"annotated {ann / args.fps:.2f}×"
    )
    print(
        "real time: no frame dropped and the lag does not grow (first ¼ ≈ last ¼); "
        "behind (frames dropped): the lag still bounded, Δt still right"
    )


if __name__ == "__main__":
    main()
