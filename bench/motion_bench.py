"""Direction + speed of 10⁷ float32 vectors: flowdir.motion.polar against bare numpy.

The baseline is ``np.arctan2(dy, dx)`` + ``np.hypot(dx, dy)``: no convention, no
zero-motion handling, no validation. Target: flowdir ≤ 1.3× its time, and peak
memory no more than the outputs need (speed + direction + moving mask).

Run:  .venv/bin/python bench/motion_bench.py [--n 10000000] [--repeats 7]
"""

from __future__ import annotations

import argparse
import statistics
import time
import tracemalloc

import numpy as np

from flowdir import motion


def baseline(dx, dy):
    return np.arctan2(dy, dx), np.hypot(dx, dy)


def flowdir_polar(dx, dy):
    return motion.polar(dx, dy, dt=0.04, reference="down-cw")


def timed(fn, dx, dy):
    t = time.perf_counter()
    fn(dx, dy)
    return time.perf_counter() - t


def peak_bytes(fn, dx, dy):
    tracemalloc.start()
    out = fn(dx, dy)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak, sum(a.nbytes for a in out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000_000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    dx = rng.normal(size=args.n).astype(np.float32)
    dy = rng.normal(size=args.n).astype(np.float32)
    dx[::1000] = dy[::1000] = 0  # some zero motion

    times = {"numpy arctan2+hypot": [], "flowdir motion.polar": []}
    fns = {"numpy arctan2+hypot": baseline, "flowdir motion.polar": flowdir_polar}
    for fn in fns.values():  # warm-up
        fn(dx, dy)
    for _ in range(args.repeats):  # interleaved, so drift hits both alike
        for name, fn in fns.items():
            times[name].append(timed(fn, dx, dy))
    base = statistics.median(times["numpy arctan2+hypot"])
    print(f"{args.n:,} float32 vectors, median of {args.repeats} interleaved runs\n")
    print(f"{'':24} {'median s':>9} {'ratio':>6} {'peak MB':>8} {'outputs MB':>10}")
    for name, fn in fns.items():
        med = statistics.median(times[name])
        peak, outb = peak_bytes(fn, dx, dy)
        print(f"{name:24} {med:9.3f} {med / base:6.2f} {peak / 1e6:8.1f} {outb / 1e6:10.1f}")
    print("\ntarget: ratio ≤ 1.30 and peak ≈ outputs")


if __name__ == "__main__":
    main()
