"""What ``flowdir video`` costs over the flow itself, apart from what its analysis costs (issue 14).

Issue 14 asks that the pipeline "cost nothing over the flow itself": decoding, the
flow and the statistics overlapped on two cores should beat the serial bare loop
(PyAV decode → gray → OpenCV DIS ultrafast). Since issue 12 every pair's motion is
also *confirmed* on the frames (:func:`flowdir.moving.scene_motion`: the camera's
motion, the evidence that something moved against it, the objects). This bench tells
the two apart, in one interleaved run of whole processes on the same clip:

* the bare loop;
* ``flowdir video --method M --out rows.csv``, as a user runs it;
* the same command with the analysis stubbed out: ``scene_motion`` returns a still,
  empty reading at once (so no evidence, camera fit, objects or moving statistics)
  — what remains is the plumbing: decoding in its thread, the estimator, the pair
  threads, statistics of an empty mask, temporal logic, rows, the CSV;

for ``M`` in ``dis-ultrafast`` (the bare loop's own estimator) and ``fast``. The
stubbed run's rows are wrong on purpose (every pair reads still): it only measures.

Run:  .venv/bin/python bench/pipeline_plumbing.py [--clip PATH] [--repeats 3]
(default clip: the texture clip of bench/video_bench.py, which renders it)
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import video_bench as vb

STUB = """
import sys
import numpy as np
import flowdir.moving as M

_cache = {}


def still(frame0, frame1, flow, **_):
    h, w = np.asarray(frame0).shape[:2]
    if (h, w) not in _cache:
        grid = ((h + 1) // 2, (w + 1) // 2)
        zero = np.zeros(grid, np.float32)
        ev = M.MotionEvidence(mask=np.zeros(grid, bool), step=2, noise=1.0, share=0.0,
                              area=0.0, gain=1.0, offset=0.0, null_residual=zero,
                              flow_residual=zero)
        _cache[(h, w)] = M.SceneMotion(evidence=ev, camera=None, still_share=1.0)
    return _cache[(h, w)]


M.scene_motion = still  # the pipeline imports it from flowdir.moving at each run
from flowdir.cli.common import main
sys.exit(main(sys.argv[1:]))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clip", type=Path, default=None)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "flowdir-bench")
    args = ap.parse_args()
    work = args.workdir
    work.mkdir(parents=True, exist_ok=True)
    vb.CHILD_ENV["PYTHONPYCACHEPREFIX"] = str(work / "pycache")
    clip = args.clip
    if clip is None:
        clip = work / f"texture-{args.frames}.mp4"
        if not clip.exists():
            vb.make_clip(clip, "texture", args.frames)
    out = str(work / "plumbing-rows.csv")
    bare = "bare loop (PyAV + gray + DIS ultrafast)"
    cmds = {bare: [sys.executable, "-c", vb.BARE, str(clip)]}
    for m in ("dis-ultrafast", "fast"):
        video = ["video", str(clip), "--method", m, "--out", out, "--quiet"]
        cmds[f"flowdir video --method {m}"] = [sys.executable, "-m", "flowdir", *video]
        cmds[f"flowdir video --method {m}, analysis stubbed (plumbing + flow)"] = [
            sys.executable, "-c", STUB, *video,
        ]  # fmt: skip
    wall: dict[str, list[float]] = {k: [] for k in cmds}
    cpu: dict[str, list[float]] = {k: [] for k in cmds}
    for cmd in cmds.values():
        vb.timed(cmd)  # warm the page cache and the bytecode
    for _ in range(args.repeats):
        for k, cmd in cmds.items():
            w, c = vb.timed(cmd)
            wall[k].append(w)
            cpu[k].append(c)
    mw = {k: statistics.median(v) for k, v in wall.items()}
    mc = {k: statistics.median(v) for k, v in cpu.items()}
    pairs = args.frames - 1 if args.clip is None else None
    print(f"\n## {clip.name}: whole processes, median of {args.repeats} interleaved runs\n")
    print("| command | wall s | × bare loop (throughput) | CPU s | CPU / bare loop |")
    print("|---|---|---|---|---|")
    for k in cmds:
        print(
            f"| {k} | {mw[k]:.2f} | {mw[bare] / mw[k]:.2f} | {mc[k]:.2f} | {mc[k] / mc[bare]:.2f} |"
        )
    if pairs:
        print(f"\n{pairs} pairs; CPU ms per pair: " + ", ".join(
            f"{k.strip()} {mc[k] / pairs * 1e3:.1f}" for k in cmds
        ))  # fmt: skip


if __name__ == "__main__":
    main()
