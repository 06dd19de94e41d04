"""Write the web app's sample clip, src/flowdir/data/sample.mp4, and its truth, sample.json.

A textured disc moves over a still textured background (:class:`flowdir.evaluate.Scene`):
``VELOCITY`` px per frame (x right, y down) for the first ``FORWARD`` frames, then back
the way it came until the clip ends — so the analysis page has a dominant direction to
find and, with an expected direction, an alert to show. The motion is exact (the
textures are rendered analytically at every position); H.264 adds a little noise.

With the defaults, the truth is: 2 px right and 1 px up per frame at 25 fps, i.e.
26.57° (right-ccw) at √5 = 2.236 px/frame = 55.90 px/s for the first 2.8 s, then
−153.43° at the same speed for the last 1.2 s.

Run:  .venv/bin/python scripts/make_sample_clip.py                 # the shipped clip
      .venv/bin/python scripts/make_sample_clip.py /tmp/big.mp4 --size 640x480 --seconds 20
"""

from __future__ import annotations

import argparse
import json
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from flowdir.evaluate import Scene, Texture

OUT = Path(__file__).resolve().parents[1] / "src" / "flowdir" / "data" / "sample.mp4"
FPS = 25
VELOCITY = (2.0, -1.0)  # px per frame, x right, y down: right and up on screen
SECONDS = 4.0
FORWARD_SHARE = 0.7  # the disc reverses after this share of the clip
SEED = 7


def positions(n: int, forward: int) -> list[float]:
    """Where along its path (in frames of motion) the disc is in each frame."""
    return [float(k if k <= forward else 2 * forward - k) for k in range(n)]


def write(
    path: Path,
    *,
    size: tuple[int, int] = (320, 240),
    seconds: float = SECONDS,
    fps: int = FPS,
    velocity: tuple[float, float] = VELOCITY,
    crf: int = 18,
) -> dict:
    """Encode the clip at ``path`` (H.264, yuv420p) and return its truth as a dict."""
    w, h = size
    n = int(round(seconds * fps))
    forward = int(round(FORWARD_SHARE * n))
    radius = min(w, h) / 3
    # The forward leg is centred on the frame; a clip too long for the frame gets a
    # proportionally slower disc, so that it never leaves the picture.
    span = np.abs(np.asarray(velocity)) * forward
    room = np.array([w - 2 * radius - 8, h - 2 * radius - 8])
    shrink = min(1.0, float(np.min(room / np.maximum(span, 1e-9))))
    v = (velocity[0] * shrink, velocity[1] * shrink)
    start = (w / 2 - v[0] * forward / 2, h / 2 - v[1] * forward / 2)
    # A bright disc on a darker background, so that people see what moves.
    disc = Texture.random(SEED, mean=170.0, std=32.0)
    ground = Texture.random(SEED + 1, mean=80.0, std=26.0)
    scene = Scene((h, w), disc, ground, velocity=v, radius=radius, center=start, edge=1.5)
    path.parent.mkdir(parents=True, exist_ok=True)
    tb = Fraction(1, 1000)
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=fps)
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        s.codec_context.time_base = s.time_base = tb
        s.options = {"crf": str(crf), "preset": "slow", "tune": "grain"}
        for i, k in enumerate(positions(n, forward)):
            g = np.clip(np.round(scene.frame(k)), 0, 255).astype(np.uint8)
            frame = av.VideoFrame.from_ndarray(np.dstack([g, g, g]), format="rgb24")
            frame.pts, frame.time_base = int(round(i * 1000 / fps)), tb
            for p in s.encode(frame):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    truth = {
        "file": path.name,
        "width": w,
        "height": h,
        "fps": fps,
        "frames": n,
        "seconds": n / fps,
        "velocity_px_per_frame": list(v),
        "axes": "x right, y down (image axes)",
        "reverses_at_s": forward / fps,
        "description": (
            f"a textured disc (radius {radius:g} px) moving {v[0]:g} px right and {-v[1]:g} px up "
            f"per frame over a still textured background for {forward / fps:g} s, then back the "
            f"way it came until {n / fps:g} s"
        ),
    }
    return truth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("out", nargs="?", type=Path, default=OUT)
    ap.add_argument("--size", default="320x240", help="WIDTHxHEIGHT in px")
    ap.add_argument("--seconds", type=float, default=SECONDS)
    ap.add_argument("--crf", type=int, default=18, help="H.264 quality (lower = bigger file)")
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))
    truth = write(args.out, size=(w, h), seconds=args.seconds, crf=args.crf)
    args.out.with_suffix(".json").write_text(json.dumps(truth, indent=2) + "\n")
    kb = args.out.stat().st_size / 1024
    print(f"wrote {args.out} ({kb:.0f} KiB) and {args.out.with_suffix('.json').name}")


if __name__ == "__main__":
    main()
