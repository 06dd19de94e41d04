"""Batch throughput with 1 and 2 Dask workers on the same clips, in one run.

Generates N synthetic clips (a moving texture, H.264), starts one LocalCluster per
worker count (single-threaded worker processes; each task sets OpenCV to one
thread), warms the workers up, then times ``flowdir.batch.run`` on all clips into
a fresh dataset, alternating the clusters so machine noise hits both alike.
``frames`` counts analysed frame pairs (each pair brings one new frame); ``cores
used`` is the workers' CPU time over the wall time: below the worker count, the
cores were busy with something else (other processes on the machine); ``frames/CPU-s``
equal across worker counts means parallel runs add no overhead.

    .venv/bin/python bench/batch_bench.py                  # 8 clips, 6 s, 640×480, fast
    .venv/bin/python bench/batch_bench.py --size 320x240 --seconds 3 --method dis-fast

Tiny tasks measure Dask's per-task cost more than the work: the second line (0.5 s
tasks) gave 1.40× where the first gives 1.62× on the same machine.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import statistics
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
from distributed import Client, LocalCluster

from flowdir import batch
from flowdir.evaluate import Texture


def write_clip(path: Path, shape: tuple[int, int], frames: int, fps: int, seed: int) -> Path:
    tex = Texture.random(seed)
    h, w = shape
    vx, vy = 1.0 + seed % 3, -0.5 * (seed % 2)
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=fps)
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        s.options = {"crf": "18", "preset": "veryfast"}
        for k in range(frames):
            g = np.clip(np.round(tex.render(shape, offset=(-k * vx, -k * vy))), 0, 255)
            g = g.astype(np.uint8)
            f = av.VideoFrame.from_ndarray(np.dstack([g, g, g]), format="rgb24")
            f.pts, f.time_base = k, Fraction(1, fps)
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


def _warm_up(path: str, method: str) -> None:
    from flowdir.video import analyze_video

    analyze_video(path, method=method)


def _worker_cpu(cluster: LocalCluster) -> float:
    """CPU seconds used so far by the cluster's worker processes (all their threads)."""
    with Client(cluster, set_as_default=False) as client:
        return sum(client.run(time.process_time).values())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--fps", type=int, default=25)
    ap.add_argument("--size", default="640x480", help="WxH")
    ap.add_argument("--method", default="fast", help="default: flowdir batch's own default")
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    ap.add_argument("--repeat", type=int, default=2, help="timed runs per worker count")
    ap.add_argument("--chunk-seconds", type=float, default=None)
    args = ap.parse_args()
    logging.getLogger("distributed").setLevel(logging.ERROR)
    w, h = (int(v) for v in args.size.lower().split("x"))
    counts = [int(v) for v in args.workers.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="flowdir-batch-bench-"))
    try:
        clips = tmp / "clips"
        clips.mkdir()
        n = int(round(args.seconds * args.fps))
        paths = [write_clip(clips / f"c{i}.mp4", (h, w), n, args.fps, i) for i in range(args.clips)]
        warm = write_clip(tmp / "warm.mp4", (h, w), 4, args.fps, 99)
        print(
            f"{len(paths)} clips × {n} frames, {w}×{h}, method {args.method}"
            f"{f', chunks of {args.chunk_seconds} s' if args.chunk_seconds else ''}",
            file=sys.stderr,
        )
        clusters = {
            k: LocalCluster(
                n_workers=k,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",
                silence_logs=logging.ERROR,
            )
            for k in counts
        }
        times: dict[int, list[float]] = {k: [] for k in counts}
        cpu: dict[int, list[float]] = {k: [] for k in counts}
        frames: dict[int, int] = {}
        try:
            for c in clusters.values():  # imports and codec set-up on every worker
                with Client(c, set_as_default=False) as client:
                    client.run(_warm_up, str(warm), args.method)
            for r in range(args.repeat):
                for k, c in clusters.items():
                    out = tmp / f"out-{k}-{r}"
                    cpu0 = _worker_cpu(c)
                    t0 = time.perf_counter()
                    res = batch.run(
                        paths,
                        out=out,
                        scheduler=c.scheduler_address,
                        method=args.method,
                        chunk_seconds=args.chunk_seconds,
                    )
                    times[k].append(time.perf_counter() - t0)
                    cpu[k].append(_worker_cpu(c) - cpu0)
                    assert not res.failed, res.failed
                    frames[k] = res.pairs
                    shutil.rmtree(out)
        finally:
            for c in clusters.values():
                c.close()
        base = statistics.median(times[counts[0]])
        print(
            "| workers | seconds | frames | frames/s | speed-up "
            "| worker CPU s | cores used | frames/CPU-s |"
        )
        print("|---:|---:|---:|---:|---:|---:|---:|---:|")
        for k in counts:
            t = statistics.median(times[k])
            c = statistics.median(cpu[k])
            print(
                f"| {k} | {t:.2f} | {frames[k]} | {frames[k] / t:.1f} | {base / t:.2f}× "
                f"| {c:.2f} | {c / t:.2f} | {frames[k] / c:.1f} |"
            )
        print(
            f"\nmedian of {args.repeat} runs each; all runs (s): "
            + "; ".join(f"{k}: {', '.join(f'{t:.2f}' for t in times[k])}" for k in counts)
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
