"""Moving objects on synthetic H.264 scenes: accuracy and cost of segmentation + tracking.

For each CRF: render :meth:`flowdir.objects.synthetic.ObjectScene.standard`
(320×240, 48 frames, 4 objects, two lines), encode with libx264, decode, then per
pair ``fast`` flow → :func:`flowdir.objects.segment` (with Lucas–Kanade velocity
refinement) → :class:`~flowdir.objects.Tracker` → :class:`~flowdir.objects.LineCounter`.

Each CRF runs twice: segment on the pair alone, and with ``before=`` (the frame
before: velocity over two intervals, as the video pipeline is to pass it).

Columns: worst object's median direction error (deg) and speed error: of the pair's
own detection, of the object row (the track's velocity over its last 0.3 s,
:meth:`~flowdir.objects.tracks.Track.recent_velocity`: what ``--objects`` writes as
``speed``/``direction_deg``) and of its track (flow direction, median speed);
whether every line count is exact, id switches per 100 object-pairs, and CPU ms
(process time, OpenCV on one thread, so a loaded shared machine distorts it less
than wall time) per pair for the flow and for objects (segment + track + count);
"share" is objects / flow, target ≲ 0.2. ``--size 640x480`` scales the scene
(objects and speeds ×2) to time the cost target at 640×480.

Run:  .venv/bin/python bench/objects_bench.py [--crf 18 23 28 35] [--size 320x240]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import cv2

from flowdir.estimators import estimate
from flowdir.objects import LineCounter, Tracker, segment
from flowdir.objects.lines import CountingLine
from flowdir.objects.synthetic import ObjectScene, read_gray, score


def scaled(scale: int) -> tuple[ObjectScene, list[CountingLine]]:
    s = ObjectScene.standard()
    if scale == 1:
        return s, s.standard_lines()
    objs = tuple(
        dataclasses.replace(
            o,
            w=o.w * scale,
            h=o.h * scale,
            x0=o.x0 * scale,
            y0=o.y0 * scale,
            vx=o.vx * scale,
            vy=o.vy * scale,
        )
        for o in s.objects
    )
    s = dataclasses.replace(s, size=(s.size[0] * scale, s.size[1] * scale), objects=objs)
    lines = [
        CountingLine(ln.name, ln.x1 * scale, ln.y1 * scale, ln.x2 * scale, ln.y2 * scale)
        for ln in ObjectScene.standard_lines()
    ]
    return s, lines


def run(
    scene: ObjectScene, lines: list[CountingLine], crf: int, tmp: Path, *, before: bool
) -> dict:
    path = scene.write(tmp / f"s{crf}.mp4", crf=crf)
    gray, times = read_gray(path)
    tracker, counter = Tracker(), LineCounter(lines)
    dets, tracked, rows = [], [], []
    t_flow = t_obj = 0.0
    for k in range(len(gray) - 1):
        t0 = time.process_time()
        flow = estimate(gray[k], gray[k + 1], method="fast", dt=times[k + 1] - times[k])
        t1 = time.process_time()
        prev = (gray[k - 1], times[k] - times[k - 1]) if before and k > 0 else None
        objs = segment(flow, frames=(gray[k], gray[k + 1]), before=prev)
        live = tracker.update(objs, t=times[k])
        counter.update(live, t=times[k])
        recent = [tr.recent_velocity() for tr in live]  # what the object rows report
        t2 = time.process_time()
        t_flow += t1 - t0
        t_obj += t2 - t1
        dets.append(objs)
        tracked.append(live)
        rows.append(
            [
                SimpleNamespace(centroid=tr.last.centroid, direction=v.direction, speed=v.speed)
                for tr, v in zip(live, recent, strict=True)
            ]
        )
    n = len(gray) - 1
    counts = {ln.name: counter.counts(ln.name) for ln in lines}
    r = score(scene, dets, tracked, counts, lines)
    rr = score(scene, rows, tracked, counts, lines)
    r["row_direction_err"], r["row_speed_err"] = rr["direction_err"], rr["speed_err"]
    r["ms_flow"], r["ms_obj"] = 1000 * t_flow / n, 1000 * t_obj / n
    return r


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--crf", type=int, nargs="+", default=[18, 23, 28, 35])
    ap.add_argument("--size", default="320x240", choices=["320x240", "640x480"])
    a = ap.parse_args()
    cv2.setNumThreads(1)
    scene, lines = scaled(1 if a.size == "320x240" else 2)
    print(
        f"scene {a.size}, {scene.n} frames, {len(scene.objects)} objects, lines "
        + ", ".join(ln.name for ln in lines)
        + "; cv2 threads 1"
    )
    print(
        "| CRF | before= | dir err ° (pair / row / track) | speed err % (pair / row / track) "
        "| counts exact | id sw / 100 | missed | ms flow | ms objects | share |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as d:
        for crf in a.crf:
            for before in (False, True):
                r = run(scene, lines, crf, Path(d), before=before)
                de, rde, tde = (
                    max(r[k].values())
                    for k in ("direction_err", "row_direction_err", "track_direction_err")
                )
                se, rse, tse = (
                    100 * max(r[k].values())
                    for k in ("speed_err", "row_speed_err", "track_speed_err")
                )
                exact = "yes" if r["counts_exact"] else "NO " + str(r["counts"])
                print(
                    f"| {crf} | {'yes' if before else 'no'} | {de:.2f} / {rde:.2f} / {tde:.2f} "
                    f"| {se:.1f} / {rse:.1f} / {tse:.1f} | {exact} "
                    f"| {r['switches_per_100']:.1f} | {r['missed']}/{r['object_pairs']} "
                    f"| {r['ms_flow']:.2f} | {r['ms_obj']:.2f} "
                    f"| {r['ms_obj'] / r['ms_flow']:.2f} |"
                )


if __name__ == "__main__":
    main()
