"""Video: accuracy on exact synthetic clips, throughput against a bare loop and motionflow.

Builds three 640×480 clips whose motion is known exactly (analytic band-limited
textures rendered at exactly moved coordinates, then H.264 at high quality):

* ``texture`` — a texture filling the frame, moving (3.2, −1.7) px/frame;
* ``object``  — a textured disc moving (2.5, 1.5) px/frame over a still textured background;
* ``pan``     — the camera pans (the background moves (−4, 0) px/frame) while the disc
  moves (+3, −1) px/frame on screen, i.e. (+7, −1) relative to the scene.

Then, in one run:

1. accuracy of ``flowdir video --method fast`` (direction error °, speed error %);
2. throughput of ``flowdir video --method fast --out rows.csv`` end to end against a bare
   loop (PyAV decode → gray → OpenCV DIS ultrafast), interleaved, whole processes; of
   ``--method dis-ultrafast``, the bare loop's own estimator, to tell what the pipeline
   adds from what the preset costs; and of the same run with ``--annotate out.mp4`` (colour
   decoding, drawing, x264 in its thread), as a ratio to the run without;
3. motionflow (pip package, its CLI, default Farneback, in its own venv because it
   needs opencv-python-headless, which conflicts with our opencv-contrib): its frames/s
   and the direction and speed of its flow (its library's estimator on the same pairs).

Run:  .venv/bin/python bench/video_bench.py [--frames 300] [--repeats 3] [--no-motionflow]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from flowdir import motion
from flowdir.evaluate import Scene, Texture
from flowdir.video import analyze_video

FPS = 30
SHAPE = (480, 640)
RADIUS = 130.0
CLIPS = {
    # name: (object velocity, background pan, has background, disc centre in frame 0)
    "texture": ((3.2, -1.7), (0.0, 0.0), False, (200.0, 260.0)),
    "object": ((2.5, 1.5), (0.0, 0.0), True, (135.0, 135.0)),
    "pan": ((3.0, -1.0), (-4.0, 0.0), True, (135.0, 345.0)),
}

BARE = """
import sys, time, av, cv2
one = sys.argv[2:] == ["one-core"]
if one: cv2.setNumThreads(1)
c = av.open(sys.argv[1]); s = c.streams.video[0]; s.thread_type = "AUTO"
if one: s.thread_count = 1
dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
prev = None; n = 0
for f in c.decode(s):
    g = f.to_ndarray(format="gray")
    if prev is not None:
        dis.calc(prev, g, None); n += 1
    prev = g
print(n)
"""

MF_FLOWS = """
import json, sys, cv2, numpy as np
from motionflow.methods import make_estimator
est = make_estimator("farneback")
cap = cv2.VideoCapture(sys.argv[1]); ok, prev = cap.read(); out = []
while True:
    ok, cur = cap.read()
    if not ok: break
    f = est(prev, cur)
    mag = np.hypot(f[..., 0], f[..., 1])
    out.append([float(f[..., 0].mean()), float(f[..., 1].mean()), float(np.median(mag))])
    prev = cur
print(json.dumps(out))
"""


def make_clip(path: Path, name: str, frames: int) -> Path:
    vel, pan, bg, center = CLIPS[name]
    fg = Texture.random(11, mean=140.0)
    back = Texture.random(12, mean=110.0) if bg else None
    scene = Scene(SHAPE, fg, back, vel, pan, radius=RADIUS, center=center)
    # Exact timestamps (k/30 s): with ms ones, dt alternates 33/34 ms and the speeds
    # in px/s are "wrong" by ±1.5% against a truth computed at 30 fps.
    tb = Fraction(1, FPS)
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=FPS)
        s.width, s.height, s.pix_fmt = SHAPE[1], SHAPE[0], "yuv420p"
        s.codec_context.time_base = s.time_base = tb
        s.options = {"crf": "10", "preset": "veryfast"}
        for k in range(frames):
            g = np.clip(np.round(scene.frame(k)), 0, 255).astype(np.uint8)
            f = av.VideoFrame.from_ndarray(np.dstack([g, g, g]), format="rgb24")
            f.pts, f.time_base = k, tb
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


def truth(name: str) -> dict[str, tuple[float, float]]:
    """True (direction°, speed px/s) of what each clip's numbers should report."""
    vel, pan, _, _ = CLIPS[name]

    def ds(v):
        return (float(motion.direction(*v)), math.hypot(*v) * FPS)

    if name == "pan":
        rel = (vel[0] - pan[0], vel[1] - pan[1])
        return {"camera": ds(pan), "objects": ds(rel)}
    return {"frame": ds(vel)}


def in_view(name: str, k: int) -> bool:
    """Whether the disc is wholly inside frames k and k + 1 (else the truth is different:
    a disc leaving the frame, then no moving object at all)."""
    vel, _, bg, (cx, cy) = CLIPS[name]
    if not bg:
        return True
    h, w = SHAPE
    for j in (k, k + 1):
        x, y = cx + j * vel[0], cy + j * vel[1]
        if not (RADIUS <= x <= w - 1 - RADIUS and RADIUS <= y <= h - 1 - RADIUS):
            return False
    return True


def accuracy(clips: dict[str, Path], method: str) -> list[tuple]:
    rows = []
    for name, path in clips.items():
        res = analyze_video(path, method=method, camera="affine")
        frame = [r for r in res.rows if r["scope"] == "frame" and in_view(name, r["frame"])]
        for what, (tdir, tspeed) in truth(name).items():
            if what == "frame":
                d = [r["direction_deg"] for r in frame]
                s = [r["speed"] for r in frame]
            elif what == "camera":
                d = [r["camera_direction_deg"] for r in frame]
                s = [r["camera_speed"] for r in frame]
            else:
                d = [r["object_direction_deg"] for r in frame]
                s = [r["object_speed"] for r in frame]
            derr = [abs(float(motion.angle_difference(x, tdir))) for x in d if x is not None]
            serr = [abs(x / tspeed - 1) * 100 for x in s]
            rows.append(
                (
                    name,
                    what,
                    len(frame),
                    tdir,
                    tspeed,
                    statistics.median(derr),
                    max(derr),
                    statistics.median(serr),
                    max(serr),
                )
            )
    return rows


#: The timed processes' environment: as an installed flowdir runs, from compiled bytecode
#: (pip writes .pyc files on install). Where PYTHONDONTWRITEBYTECODE is set (a sandbox),
#: every ``flowdir video`` process would compile flowdir's modules from source again,
#: ~0.1 s CPU a process that the bare loop (numpy, av and cv2 only) never pays.
CHILD_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def timed(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float]:
    """Wall seconds and CPU seconds (user + system, all threads) of one process."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env or CHILD_ENV)
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def motionflow_env(work: Path) -> Path | None:
    venv = work / "motionflow-venv"
    py = venv / "bin" / "python"
    if not py.exists():
        print("creating a venv for motionflow (pip install motionflow) …", flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        p = subprocess.run(
            [str(py), "-m", "pip", "install", "-q", "motionflow"], capture_output=True, text=True
        )
        if p.returncode != 0:
            print(f"motionflow could not be installed: {p.stderr.strip()[-300:]}")
            return None
    return venv


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--method", default="fast")
    ap.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "flowdir-bench")
    ap.add_argument("--no-motionflow", action="store_true")
    ap.add_argument(
        "--before",
        type=Path,
        help="Another checkout's src folder: its flowdir video runs too, interleaved "
        "(before/after a change in one run)",
    )
    ap.add_argument(
        "--annotated-only",
        action="store_true",
        help="Skip the accuracy table; time only the bare loop, the method's run and the "
        "annotated run (with --before: both trees')",
    )
    args = ap.parse_args()
    work = args.workdir
    work.mkdir(parents=True, exist_ok=True)
    CHILD_ENV["PYTHONPYCACHEPREFIX"] = str(work / "pycache")  # not in the source tree
    clips = {}
    for name in CLIPS:
        path = work / f"{name}-{args.frames}.mp4"
        if not path.exists():
            print(f"rendering {path.name} …", flush=True)
            make_clip(path, name, args.frames)
        clips[name] = path
    pairs = args.frames - 1

    if not args.annotated_only:
        print(
            f"\n## accuracy, method {args.method}, {SHAPE[1]}×{SHAPE[0]}, "
            "pairs with the disc in view\n"
        )
        print(
            "| clip | what | pairs | true dir ° | true px/s | median dir err ° | max dir err ° "
            "| median speed err % | max speed err % |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for r in accuracy(clips, args.method):
            print(
                f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.2f} | {r[4]:.1f} | {r[5]:.3f} | "
                f"{r[6]:.3f} | {r[7]:.3f} | {r[8]:.3f} |"
            )

    clip = str(clips["texture"])

    def ours_cmd(method: str, *extra: str) -> list[str]:
        out = str(work / "rows.csv")
        return [sys.executable, "-m", "flowdir", "video", clip, "--method", method,
                "--out", out, "--quiet", *extra]  # fmt: skip

    # The same estimator as the bare loop, to show what the pipeline adds or costs apart
    # from the preset's own price (the fast preset's DIS costs about 3× ultrafast's);
    # each with objects (the default: evidence, segmentation, tracks) and without.
    m = args.method
    own = f"flowdir video --method {m} --out rows.csv"
    annotated = f"{own} --annotate out.mp4"
    bare = "bare loop (PyAV + gray + DIS ultrafast)"
    # The premise is a loop that uses one core; OpenCV's DIS (parallel_for_) and
    # PyAV's frame threads keep both busy. The loop held to one core shows what that gives.
    bare1 = "bare loop on one core (cv2.setNumThreads(1), one decoder thread)"
    ultra = "flowdir video --method dis-ultrafast --out rows.csv"
    cmds = {
        bare: [sys.executable, "-c", BARE, clip],
        bare1: [sys.executable, "-c", BARE, clip, "one-core"],
        own: ours_cmd(m),
        f"{own} --no-objects": ours_cmd(m, "--no-objects"),
        ultra: ours_cmd("dis-ultrafast"),
        f"{ultra} --no-objects": ours_cmd("dis-ultrafast", "--no-objects"),
        # the annotated video: colour decoding, drawing and x264 on top of the same run
        annotated: ours_cmd(m, "--annotate", str(work / "annotated.mp4")),
    }
    if args.annotated_only:
        cmds = {k: cmds[k] for k in (bare, own, annotated)}
    envs: dict[str, dict[str, str]] = {}
    before_of: dict[str, str] = {}
    if args.before is not None:  # the same commands from the other tree, in the same rounds
        before_env = {**CHILD_ENV, "PYTHONPATH": str(args.before.resolve())}
        for k in [own, ultra, annotated]:
            if k in cmds:
                before_of[k] = f"{k} (before: {args.before})"
                cmds[before_of[k]] = cmds[k]
                envs[before_of[k]] = before_env
    targets = {own: "≥ 0.6", f"{own} --no-objects": "≥ 0.6", ultra: "≥ 1.0",
               f"{ultra} --no-objects": "≥ 1.0"}  # fmt: skip
    times: dict[str, list[float]] = {k: [] for k in cmds}
    cpu: dict[str, list[float]] = {k: [] for k in cmds}
    for k, cmd in cmds.items():
        timed(cmd, envs.get(k))  # warm the page cache and imports
    for _ in range(args.repeats):
        for k, cmd in cmds.items():
            wall, c = timed(cmd, envs.get(k))
            times[k].append(wall)
            cpu[k].append(c)
    med = {k: statistics.median(v) for k, v in times.items()}
    mcpu = {k: statistics.median(v) for k, v in cpu.items()}
    mb = med[bare]
    mo = med[own]
    print(f"\n## throughput, whole processes, median of {args.repeats} interleaved runs\n")
    # CPU s: what the process used on all its threads, start-up included; on a busy
    # machine it is steadier than wall time (two cores give at most 2 CPU s a second)
    print(
        "| command | s | pairs/s | ratio to bare loop | target | CPU s | CPU / bare loop "
        "| cores busy |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for k, t in med.items():
        print(
            f"| {k} | {t:.2f} | {pairs / t:.1f} | {mb / t:.2f} | {targets.get(k, '')} "
            f"| {mcpu[k]:.2f} | {mcpu[k] / mcpu[bare]:.2f} | {mcpu[k] / t:.2f} |"
        )
    # What 1.0× leaves: two cores for the bare loop's wall time, less what the loop uses
    cores = os.cpu_count() or 1
    spare = cores * mb - mcpu[bare]
    print(
        f"\nThe bare loop keeps {mcpu[bare] / mb:.2f} of {cores} cores busy: matching it "
        f"leaves {spare:.2f} CPU s ({spare / pairs * 1e3:.2f} ms a pair) for everything "
        "flowdir does beyond the loop (start-up, evidence, statistics, objects, rows)."
    )
    ratio = mo / med[annotated]
    print(f"\nannotated / {args.method} alone, throughput: {ratio:.2f}× (target ≥ 0.75×)")
    rounds = sorted(a / b for a, b in zip(times[own], times[annotated], strict=True))
    print(f"  per round (each pair of runs side by side): {rounds[0]:.2f}–{rounds[-1]:.2f}×")
    cratio = mcpu[own] / mcpu[annotated]
    print(f"annotated / {args.method} alone, CPU: {cratio:.2f}×")
    if annotated in before_of and own in before_of:
        bo, ba = before_of[own], before_of[annotated]
        print(
            f"before: annotated / {args.method} alone, throughput {med[bo] / med[ba]:.2f}×, "
            f"CPU {mcpu[bo] / mcpu[ba]:.2f}×; per round (after, before): "
            + ", ".join(
                f"({times[own][i] / times[annotated][i]:.2f}, {times[bo][i] / times[ba][i]:.2f})"
                for i in range(args.repeats)
            )
        )

    if args.no_motionflow:
        return
    venv = motionflow_env(work)
    if venv is None:
        return
    mf = [str(venv / "bin" / "motionflow"), clip, "-o", str(work / "mf_out.mp4")]
    t_mf = [timed(mf)[0] for _ in range(max(1, args.repeats - 1))]
    mm = statistics.median(t_mf)
    p = subprocess.run(
        [str(venv / "bin" / "python"), "-c", MF_FLOWS, clip],
        capture_output=True,
        text=True,
        check=True,
    )
    flows = json.loads(p.stdout)
    tdir, tspeed = truth("texture")["frame"]
    mf_d = [
        abs(float(motion.angle_difference(motion.direction(dx, dy), tdir))) for dx, dy, _ in flows
    ]
    mf_s = [abs(m * FPS / tspeed - 1) * 100 for _, _, m in flows]
    ours_res = analyze_video(clip, method=args.method)
    od = [abs(float(motion.angle_difference(r["direction_deg"], tdir))) for r in ours_res.rows]
    osp = [abs(r["speed"] / tspeed - 1) * 100 for r in ours_res.rows]
    print(
        "\n## against motionflow 0.1 (its CLI: Farneback + HSV video; its library's flow "
        "for direction and speed)\n"
    )
    print("| tool | pairs/s | median dir err ° | median speed err % |")
    print("|---|---|---|---|")
    print(
        f"| motionflow CLI | {pairs / mm:.1f} | {statistics.median(mf_d):.3f} | "
        f"{statistics.median(mf_s):.3f} |"
    )
    print(
        f"| flowdir video --method {args.method} | {pairs / mo:.1f} | "
        f"{statistics.median(od):.3f} | {statistics.median(osp):.3f} |"
    )
    print(f"\nflowdir / motionflow frames per second: {mm / mo:.1f}×")


if __name__ == "__main__":
    main()
