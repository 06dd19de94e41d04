"""Per-pair CPU breakdown of ``flowdir video`` on a 640×480 clip (issue 14).

Every stage of the pipeline is wrapped (monkey-patched for the run) with a timer of
the calling thread's CPU time (:func:`time.thread_time`), *exclusive* of the stages it
calls, so the column adds up: decode (PyAV, in the prefetch thread), gray (and colour)
conversion, pyrDown, DIS, upscale (flow resized back), the rest of ``estimate``
(checks, large-motion check), evidence/camera (``moving.scene_motion``), object cells,
statistics, segmentation, the still gate, tracking, temporal, row building and writing.
Whatever the process spent outside every stage (thread hand-offs, futures, queues,
Python glue, GIL switching, imports excluded) is the ``untracked`` line: process CPU
minus the stages' sum. CPU time, not wall time: the machine is shared, and CPU is what
two cores have to give.

The serial bare loop (PyAV decode → gray → DIS ultrafast) is timed the same way in the
same process, for the reference the issue measures against.

Run:  .venv/bin/python bench/pipeline_profile.py [--clip PATH] [--frames 300]
      [--methods dis-ultrafast,fast] [--no-objects-too] [--annotate]
"""

from __future__ import annotations

import argparse
import functools
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

ORDER = [
    "decode",
    "gray/colour conversion",
    "pyrDown",
    "DIS",
    "upscale",
    "large-motion test (estimators.large)",
    "FlowField (dx, dy de-interleaved)",
    "estimate: the rest (checks, glue)",
    "evidence/camera (scene_motion)",
    "object cells",
    "statistics",
    "segmentation",
    "still gate",
    "tracking + lines",
    "object rows",
    "temporal (smoothing, alerts)",
    "row building",
    "row writing",
    "annotate: drawing",
    "annotate: reading (viz.annotation)",
    "annotate: encoder hand-off",
    "annotate: encoder thread (cvtColor, PyAV; not x264's threads)",
]


class Timers:
    """Exclusive CPU time per stage, per thread stack (a stage's children are not its own)."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self.lock = threading.Lock()
        self.local = threading.local()

    def wrap(self, name: str, fn: Any) -> Any:
        @functools.wraps(fn)
        def timed(*a: Any, **k: Any) -> Any:
            stack = self.local.__dict__.setdefault("stack", [])
            stack.append(0.0)  # children's time
            t = time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                el = time.thread_time() - t
                child = stack.pop()
                if stack:
                    stack[-1] += el
                with self.lock:
                    self.cpu[name] += el - child
                    self.calls[name] += 1

        return timed

    def gen(self, name: str, genfn: Any) -> Any:
        """A generator function whose every ``next`` is timed as ``name``."""

        @functools.wraps(genfn)
        def timed(*a: Any, **k: Any) -> Any:
            it = genfn(*a, **k)
            step = self.wrap(name, lambda: next(it, _END))
            while True:
                item = step()
                if item is _END:
                    return
                yield item

        return timed


_END = object()


def patch(tm: Timers) -> list[tuple[Any, str, Any]]:
    """Wrap the pipeline's stages; returns what to restore."""
    import importlib

    import cv2

    from flowdir import estimators, field, moving
    from flowdir._results import RowWriter
    from flowdir.estimators import opencv, presets, refine
    from flowdir.field import FlowField
    from flowdir.moving import Persistence
    from flowdir.objects.stage import ObjectStage
    from flowdir.video import annotate, pipeline, sources
    from flowdir.video.results import PairResult
    from flowdir.video.temporal import Temporal

    seg = importlib.import_module("flowdir.objects.segment")
    saved: list[tuple[Any, str, Any]] = []

    def put(obj: Any, attr: str, new: Any) -> None:
        saved.append((obj, attr, getattr(obj, attr)))
        setattr(obj, attr, new)

    put(sources.VideoFileSource, "_frames", tm.gen("decode", sources.VideoFileSource._frames))
    put(
        sources.VideoFileSource,
        "_convert",
        tm.wrap("gray/colour conversion", sources.VideoFileSource._convert),
    )
    # pyrDown and the resize back, wherever the estimators call them
    proxy = type("cv2proxy", (), {})()
    for k in dir(cv2):
        if not k.startswith("__"):
            try:
                setattr(proxy, k, getattr(cv2, k))
            except (AttributeError, TypeError):
                pass
    proxy.pyrDown = tm.wrap("pyrDown", cv2.pyrDown)
    proxy.resize = tm.wrap("upscale", cv2.resize)
    for mod in (refine, presets):
        put(mod, "cv2", proxy)
    if hasattr(estimators, "_frames") and hasattr(estimators._frames, "cv2"):
        put(estimators._frames, "cv2", proxy)
    call = opencv.call_opencv

    def call_opencv(method: str, fn: Any) -> Any:
        if method == "dis":
            return tm.wrap("DIS", call)(method, fn)
        return call(method, fn)

    put(opencv, "call_opencv", call_opencv)
    put(estimators, "estimate", tm.wrap("estimate: the rest (checks, glue)", estimators.estimate))
    put(
        presets,
        "_large_motion",
        tm.wrap("large-motion test (estimators.large)", presets._large_motion),
    )
    put(
        FlowField,
        "__post_init__",
        tm.wrap("FlowField (dx, dy de-interleaved)", FlowField.__post_init__),
    )
    put(
        FlowField,
        "from_array",
        classmethod(tm.wrap("FlowField (dx, dy de-interleaved)", FlowField.from_array.__func__)),
    )
    put(moving, "scene_motion", tm.wrap("evidence/camera (scene_motion)", moving.scene_motion))
    put(pipeline, "_object_cells", tm.wrap("object cells", pipeline._object_cells))
    put(FlowField, "statistics", tm.wrap("statistics", FlowField.statistics))
    sampled = getattr(field, "_Sampled", None)  # (absent from older trees: --before runs)
    if sampled is not None:  # the flow read once on the statistics' grid, frame and regions
        put(sampled, "__init__", tm.wrap("statistics", sampled.__init__))
        put(sampled, "statistics", tm.wrap("statistics", sampled.statistics))
    put(seg, "segment", tm.wrap("segmentation", seg.segment))
    put(Persistence, "update", tm.wrap("still gate", Persistence.update))
    put(ObjectStage, "update", tm.wrap("tracking + lines", ObjectStage.update))
    put(ObjectStage, "rows", tm.wrap("object rows", ObjectStage.rows))
    put(Temporal, "update", tm.wrap("temporal (smoothing, alerts)", Temporal.update))
    put(PairResult, "rows", tm.wrap("row building", PairResult.rows))
    put(RowWriter, "write", tm.wrap("row writing", RowWriter.write))
    from flowdir import viz

    put(viz, "annotate_frame", tm.wrap("annotate: drawing", viz.annotate_frame))
    if hasattr(viz, "_draw_annotation"):
        put(viz, "_draw_annotation", tm.wrap("annotate: drawing", viz._draw_annotation))
        put(viz, "annotation", tm.wrap("annotate: reading (viz.annotation)", viz.annotation))
    put(
        annotate.AnnotatedWriter,
        "_run",
        tm.wrap(
            "annotate: encoder thread (cvtColor, PyAV; not x264's threads)",
            annotate.AnnotatedWriter._run,
        ),
    )
    put(
        annotate.AnnotatedWriter,
        "write",
        tm.wrap("annotate: encoder hand-off", annotate.AnnotatedWriter.write),
    )
    return saved


def restore(saved: list[tuple[Any, str, Any]]) -> None:
    for obj, attr, old in reversed(saved):
        setattr(obj, attr, old)


def bare_loop(clip: str) -> tuple[int, dict[str, float]]:
    """PyAV decode → gray → DIS ultrafast, serial, CPU per part."""
    import av
    import cv2

    out = {"decode": 0.0, "gray/colour conversion": 0.0, "DIS": 0.0}
    c = av.open(clip)
    s = c.streams.video[0]
    s.thread_type = "AUTO"
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
    prev = None
    n = 0
    it = c.decode(s)
    p0 = time.process_time()
    while True:
        t = time.thread_time()
        f = next(it, None)
        out["decode"] += time.thread_time() - t
        if f is None:
            break
        t = time.thread_time()
        g = f.to_ndarray(format="gray")
        out["gray/colour conversion"] += time.thread_time() - t
        if prev is not None:
            t = time.thread_time()
            dis.calc(prev, g, None)
            out["DIS"] += time.thread_time() - t
            n += 1
        prev = g
    c.close()
    # PyAV's frame threads decode outside this thread: their CPU is process - thread sum
    out["process"] = time.process_time() - p0
    return n, out


def profile(clip: str, method: str, objects: bool, annotate: Path | None) -> tuple[int, dict]:
    from flowdir.video import analyze_video

    tm = Timers()
    saved = patch(tm)
    rows = Path(tempfile.gettempdir()) / "flowdir-profile-rows.csv"
    try:
        p0, w0 = time.process_time(), time.perf_counter()
        res = analyze_video(clip, method=method, objects=objects, out=rows, annotate=annotate)
        proc, wall = time.process_time() - p0, time.perf_counter() - w0
    finally:
        restore(saved)
    n = int(res.summary.get("pairs") or len({r["pair"] for r in res.rows}))
    out = dict(tm.cpu)
    out["process"] = proc
    out["wall"] = wall
    return n, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", type=Path, default=None)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--methods", default="dis-ultrafast,fast")
    ap.add_argument("--no-objects-too", action="store_true", help="also profile --no-objects")
    ap.add_argument("--annotate", action="store_true", help="also profile --annotate")
    args = ap.parse_args()
    from flowdir.video import keep_freed_memory

    keep_freed_memory()  # as `flowdir video` does: freed buffers are reused, not page-faulted
    clip = args.clip
    if clip is None:
        sys.path.insert(0, str(Path(__file__).parent))
        import video_bench as vb

        work = Path(tempfile.gettempdir()) / "flowdir-bench"
        work.mkdir(parents=True, exist_ok=True)
        clip = work / f"object-{args.frames}.mp4"
        if not clip.exists():
            print(f"rendering {clip.name} …", flush=True)
            vb.make_clip(clip, "object", args.frames)
    clip = str(clip)
    runs: dict[str, tuple[int, dict]] = {}
    bare_loop(clip)  # warm
    runs["bare loop"] = bare_loop(clip)
    for m in args.methods.split(","):
        runs[m] = profile(clip, m, True, None)
        if args.no_objects_too:
            runs[f"{m} --no-objects"] = profile(clip, m, False, None)
        if args.annotate:
            ann = Path(tempfile.gettempdir()) / "flowdir-profile.mp4"
            runs[f"{m} --annotate"] = profile(clip, m, True, ann)
    names = list(runs)
    print(f"\n## CPU ms per pair, {clip}\n")
    print("| stage | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for stage in ORDER:
        vals = [runs[k][1].get(stage) for k in names]
        if all(not v for v in vals):
            continue
        cells = [
            "" if not v else f"{1000 * v / runs[k][0]:.2f}"
            for v, k in zip(vals, names, strict=True)
        ]
        print(f"| {stage} | " + " | ".join(cells) + " |")
    tracked = {k: sum(v for s, v in runs[k][1].items() if s in ORDER) for k in names}
    unt = [1000 * (runs[k][1]["process"] - tracked[k]) / runs[k][0] for k in names]
    print("| untracked (hand-offs, glue, PyAV frame threads, GIL) | "
          + " | ".join(f"{u:.2f}" for u in unt) + " |")  # fmt: skip
    print("| **process CPU** | "
          + " | ".join(f"**{1000 * runs[k][1]['process'] / runs[k][0]:.2f}**" for k in names)
          + " |")  # fmt: skip
    print("| pairs | " + " | ".join(str(runs[k][0]) for k in names) + " |")
    print(
        "\nCPU-bound pairs/s on two cores (2 / process CPU per pair): "
        + ", ".join(f"{k} {2 * runs[k][0] / runs[k][1]['process']:.0f}" for k in names)
        + "; the serial bare loop on one core: "
        f"{runs['bare loop'][0] / runs['bare loop'][1]['process']:.0f}"
    )


if __name__ == "__main__":
    main()
