"""Peak memory of ``flowdir video`` on a long 1080p clip (default: 10 minutes at 30 fps).

The clip is made here: flowdir's periodic band-limited texture (1920×1080) that moves (3, −2) px per
frame, H.264. It is written once into --workdir and reused. Then ``flowdir video CLIP
--method fast --out rows.parquet --quiet`` runs as a child process, and its peak
resident memory (``getrusage(RUSAGE_CHILDREN).ru_maxrss``) and time are printed with
a short clip of the same size for comparison: streaming means the peak does not grow
with the length. Target: < 400 MB for the 10-minute clip.

Run:  .venv/bin/python bench/video_memory.py [--minutes 10] [--method fast]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from flowdir import evaluate

W, H, FPS = 1920, 1080, 30


def make_clip(path: Path, frames: int) -> None:
    # periodic, so np.roll moves it exactly
    tex = np.clip(np.rint(evaluate.texture((H, W))), 0, 255).astype(np.uint8)
    tb = Fraction(1, FPS)
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=FPS)
        s.width, s.height, s.pix_fmt = W, H, "yuv420p"
        s.codec_context.time_base = s.time_base = tb
        s.options = {"crf": "20", "preset": "ultrafast"}
        for k in range(frames):
            g = np.roll(tex, (-2 * k, 3 * k), axis=(0, 1))  # right 3 px, up 2 px per frame
            f = av.VideoFrame.from_ndarray(np.ascontiguousarray(g), format="gray")
            f.pts, f.time_base = k, tb
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


# A fresh process per measurement, so that RUSAGE_CHILDREN holds that one run's peak.
WRAP = """
import resource, subprocess, sys
subprocess.run([sys.executable, "-m", "flowdir", "video", *sys.argv[1:], "--quiet"],
               check=True, stdout=subprocess.DEVNULL)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
"""


def measure(clip: Path, method: str, out: Path) -> tuple[float, float]:
    """Seconds and peak RSS (MB) of one ``flowdir video`` process."""
    t = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-c", WRAP, str(clip), "--method", method, "--out", str(out)],
        check=True,
        capture_output=True,
        text=True,
    )
    return time.perf_counter() - t, int(p.stdout.strip()) / 1024  # ru_maxrss is in kB


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--method", default="fast")
    ap.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "flowdir-bench")
    args = ap.parse_args()
    args.workdir.mkdir(parents=True, exist_ok=True)
    short = args.workdir / "1080p-10s.mp4"
    long = args.workdir / f"1080p-{args.minutes:g}min.mp4"
    for path, frames in ((short, 10 * FPS), (long, int(args.minutes * 60 * FPS))):
        if not path.exists():
            print(f"writing {path.name} ({frames} frames) …", flush=True)
            make_clip(path, frames)
    rows = []
    for path in (short, long):
        secs, mb = measure(path, args.method, args.workdir / "rows.parquet")
        with av.open(str(path)) as c:
            n = c.streams.video[0].frames
        rows.append((path.name, n, secs, n / secs, mb))
    print(f"\nflowdir video --method {args.method}, {W}×{H}\n")
    print("| clip | frames | seconds | frames/s | peak RSS MB |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.1f} | {r[3]:.1f} | {r[4]:.0f} |")
    print("\ntarget: peak < 400 MB for the long clip")


if __name__ == "__main__":
    main()
