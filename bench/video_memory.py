"""Peak memory of ``flowdir video`` on long 1080p clips: flat in the clip's length?

The clips are made here: flowdir's periodic band-limited texture (1920×1080) that moves
(3, −2) px per frame, H.264 (libx264 ultrafast, crf 20), at ``--fps``. Each is written
once into --workdir and reused. Then ``flowdir video CLIP --method fast --out
rows.parquet --quiet`` (and, with ``--annotate``, the same with ``--annotate out.mp4``)
runs as a child process per clip, and its peak resident memory
(``getrusage(RUSAGE_CHILDREN).ru_maxrss`` of a fresh wrapper process) and time are
printed. With ``--before SRC`` (a checkout's ``src``, e.g. made by ``git worktree add
/tmp/before HEAD``) each clip also runs that code first (``PYTHONPATH``), interleaved,
and the two runs' rows are compared (the same rows, or which columns differ).
With ``--load N`` each measured run (before and after alike) shares the machine with N
busy CPU processes (``while True: pass``), started before the run and killed after it:
the pipeline's threads are then scheduled late, as on a machine others load too
(several values, e.g. ``--load 0 2``, measure each clip under each, interleaved).
Streaming means the peak does not grow with the length: give several lengths
(``--minutes 0.25 1 3 10``); where 10 minutes take too long on a machine, the slope
over the shorter ones is the measurement (MB per minute, least squares). Target:
< 400 MB for a 10-minute clip.

Run:  .venv/bin/python bench/video_memory.py [--minutes 0.25 10] [--fps 25] [--annotate]
      [--before /tmp/before/src] [--load 0 2]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from flowdir import evaluate

W, H = 1920, 1080


def make_clip(path: Path, frames: int, fps: int) -> None:
    # periodic, so np.roll moves it exactly
    tex = np.clip(np.rint(evaluate.texture((H, W))), 0, 255).astype(np.uint8)
    tb = Fraction(1, fps)
    tmp = path.with_suffix(".part.mp4")  # an interrupted run leaves no short clip behind
    with av.open(str(tmp), "w") as c:
        s = c.add_stream("libx264", rate=fps)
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
    tmp.replace(path)


# A fresh process per measurement, so that RUSAGE_CHILDREN holds that one run's peak.
WRAP = """
import resource, subprocess, sys
subprocess.run([sys.executable, "-m", "flowdir", "video", *sys.argv[1:], "--quiet"],
               check=True, stdout=subprocess.DEVNULL)
r = resource.getrusage(resource.RUSAGE_CHILDREN)
print(r.ru_maxrss, r.ru_utime + r.ru_stime)
"""


@contextlib.contextmanager
def busy(n: int) -> Iterator[None]:
    """``n`` processes spinning on a CPU each while the block runs (0: none)."""
    procs = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL)
        for _ in range(n)
    ]
    try:
        time.sleep(0.2 if n else 0)  # running before the measured process starts
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def measure(
    clip: Path, method: str, out: Path, *extra: str, src: Path | None = None
) -> tuple[float, float, float]:
    """Seconds, CPU seconds (user + system) and peak RSS (MB) of one ``flowdir video``
    process (CPU time, unlike the wall time, holds on a machine others load too), of
    the code in ``src`` (a checkout's ``src`` folder; None: the installed flowdir)."""
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(src), env.get("PYTHONPATH", "")]).rstrip(
            os.pathsep
        )
    t = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-c", WRAP, str(clip), "--method", method, "--out", str(out), *extra],
        check=True,
        capture_output=True,
        text=True,
        env=env,
    )
    rss, cpu = p.stdout.split()
    return time.perf_counter() - t, float(cpu), int(rss) / 1024  # ru_maxrss is in kB


def same_rows(a: Path, b: Path) -> str:
    """'same rows' when two parquet files hold equal tables, else what differs."""
    import pyarrow.parquet as pq

    ta, tb = pq.read_table(a), pq.read_table(b)
    if ta.equals(tb):
        return "same rows"
    if ta.schema != tb.schema or ta.num_rows != tb.num_rows:
        return (
            f"DIFFERENT: {ta.num_rows} vs {tb.num_rows} rows, schema equal {ta.schema == tb.schema}"
        )
    cols = [n for n in ta.column_names if not ta[n].equals(tb[n])]
    return f"DIFFERENT columns: {', '.join(cols)}"


def slope(xs: list[float], ys: list[float]) -> float:
    """Least-squares MB per minute (0 with a single length)."""
    if len(set(xs)) < 2:
        return 0.0
    return float(np.polyfit(xs, ys, 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[1 / 6, 10.0])
    ap.add_argument("--fps", type=int, default=25)
    ap.add_argument("--method", default="fast")
    ap.add_argument("--annotate", action="store_true", help="also with --annotate out.mp4")
    ap.add_argument("--before", type=Path, help="a checkout's src: also run it, interleaved")
    ap.add_argument(
        "--load",
        type=int,
        nargs="+",
        default=[0],
        help="busy CPU processes beside each measured run (several: each, interleaved)",
    )
    ap.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "flowdir-bench")
    args = ap.parse_args()
    args.workdir.mkdir(parents=True, exist_ok=True)
    clips = []
    for minutes in sorted(args.minutes):
        frames = int(round(minutes * 60 * args.fps))
        path = args.workdir / f"1080p-{args.fps}fps-{frames}f.mp4"
        if not path.exists():
            print(f"writing {path.name} ({frames} frames) …", flush=True)
            make_clip(path, frames, args.fps)
        clips.append((minutes, frames, path))
    runs = {"": ()}
    if args.annotate:
        runs[" --annotate"] = ("--annotate", str(args.workdir / "annotated-1080p.mp4"))
    sides = {"": None} if args.before is None else {" (before)": args.before, "": None}
    loads = {"": 0} if args.load == [0] else {f" load {n}": n for n in args.load}
    runs = {
        side + name + lname: (src, extra, n)
        for lname, n in loads.items()
        for name, extra in runs.items()
        for side, src in sides.items()
    }
    rows = []
    for minutes, frames, path in clips:
        for name, (src, extra, n) in runs.items():
            out = args.workdir / f"rows{'-before' if src else ''}.parquet"
            with busy(n):
                secs, cpu, mb = measure(path, args.method, out, *extra, src=src)
            rows.append((name, minutes, frames, secs, frames / secs, cpu / frames * 1e3, mb))
            print(f"  {path.name}{name}: {secs:.0f} s, {cpu:.0f} s CPU, {mb:.0f} MB", flush=True)
            if src is None and args.before is not None:
                print(f"    {same_rows(args.workdir / 'rows-before.parquet', out)}", flush=True)
    under = ", ".join(f"{n} busy CPU process{'es' * (n != 1)}" for n in args.load)
    print(
        f"\nflowdir video --method {args.method}, {W}×{H} at {args.fps} fps, "
        f"on {os.cpu_count()} cores with {under} beside each run\n"
    )
    print("| run | minutes | frames | seconds | frames/s | CPU ms/frame | peak RSS MB |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| flowdir video{r[0]} | {r[1]:.2f} | {r[2]} | {r[3]:.1f} | {r[4]:.1f} | {r[5]:.0f} "
            f"| {r[6]:.0f} |"
        )
    for name in runs:
        pts = [(r[1], r[6]) for r in rows if r[0] == name]
        s = slope([m for m, _ in pts], [mb for _, mb in pts])
        at10 = pts[-1][1] + s * (10 - pts[-1][0])
        print(
            f"\nflowdir video{name}: {s:+.2f} MB per minute of clip; at 10 minutes "
            f"{'measured' if pts[-1][0] >= 10 else 'extrapolated'} "
            f"{pts[-1][1] if pts[-1][0] >= 10 else at10:.0f} MB (target < 400 MB)"
        )


if __name__ == "__main__":
    main()
