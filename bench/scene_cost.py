"""CPU cost of ``scene_motion`` (motion evidence + camera decision) per 640×480 pair,
old vs new, in one run.

Per pair kind (synthetic 640×480 H.264 frames: still, small object, car filling the
view, pan, dashcam-like expansion; and frames of ``../shared/data/real/*.mp4`` when
present, resized to 640×480), the CPU time (``time.process_time``, OpenBLAS workers
included; ``cv2.setNumThreads(1)``, median over ``--runs``) of

* ``flow``: the ``--method`` flow of one pair (for scale),
* ``old``: ``scene_motion`` of an older commit (``--old``, default HEAD: ``git show`` of
  its ``_cells.py``, ``camera.py``, ``field.py`` and ``moving.py``, loaded as private
  modules ``flowdir._old_*`` that import one another),
* ``new``: ``scene_motion`` of the working tree,

called as the video pipeline calls it: read-only frames, each the second frame of one
pair and the first of the next (fresh copies every run, so each frame's reduction is
made once, on its first pair, as in a video; no cache is carried over runs). Old and
new run interleaved, on the same frames and flows. ``identical`` says whether both give
the same evidence mask, null residual and noise σ, camera kind, ambiguity and
displacement on every pair.

    .venv/bin/python bench/scene_cost.py [--old REV] [--method fast] [--runs 25] [--no-real]
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from flowdir.estimators import estimate  # noqa: E402
from flowdir.evaluate import Texture  # noqa: E402
from flowdir.objects.synthetic import read_gray, write_clip  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "real"
SHAPE = (480, 640)
N = 6  # frames per clip: 5 pairs


def load_old(rev: str):
    """_cells.py, camera.py, field.py and moving.py of ``rev`` as private modules
    (flowdir._old__cells, …), their relative imports pointed at each other: the old
    evidence and camera decision whole, beside the working tree's."""
    mods = {}
    names = ("_cells", "camera", "field", "moving")
    for name in names:
        src = subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{rev}:src/flowdir/{name}.py"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        for dep in names:
            src = src.replace(f"from .{dep} import", f"from ._old_{dep} import")
        full = f"flowdir._old_{name}"
        spec = importlib.util.spec_from_loader(full, loader=None)
        mod = importlib.util.module_from_spec(spec)
        mod.__package__ = "flowdir"
        sys.modules[full] = mod
        exec(compile(src, f"<{rev}:{name}.py>", "exec"), mod.__dict__)
        mods[name] = mod
    return mods["field"], mods["moving"]


def synthetic(kind: str, tmp: Path, seed: int = 0) -> list[np.ndarray]:
    h, w = SHAPE
    bg = Texture.random(seed, std=30.0)
    fg = Texture.random(seed + 7, mean=150.0, std=40.0)
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    imgs = []
    for k in range(N):
        if kind == "pan":
            img = bg.render(SHAPE, offset=(-4.0 * k, -1.0 * k))
        elif kind == "expansion":
            s = 1.0 + 0.02 * k  # zoom about a focus above the centre
            fx0, fy0 = w / 2, 0.4 * h
            mx = (fx0 + (xx - fx0) / s).astype(np.float32)
            my = (fy0 + (yy - fy0) / s).astype(np.float32)
            base = bg.render(SHAPE).astype(np.float32)
            img = cv2.remap(base, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        else:
            img = bg.render(SHAPE).astype(np.float64)
            if kind in ("object", "car"):
                bw, bh = (48, 40) if kind == "object" else (int(0.75 * w), int(0.8 * h))
                x0, y0 = (100, 200) if kind == "object" else (8, (h - bh) // 2)
                v = (4.0, 0.0) if kind == "object" else (3.0, 0.0)
                xs, ys = int(round(x0 + v[0] * k)), y0
                m = (xx >= xs) & (xx < xs + bw) & (yy >= ys) & (yy < ys + bh)
                img = np.where(m, fg.render(SHAPE, offset=(-v[0] * k, -v[1] * k)), img)
        img = np.asarray(img, np.float64) + rng.normal(0, 2.0, SHAPE)
        imgs.append(img)
    path = write_clip(tmp / f"{kind}.mp4", imgs, [k / 25 for k in range(N)], crf=23)
    return read_gray(path)[0]


def real(path: Path, start: float) -> list[np.ndarray]:
    import av

    out = []
    with av.open(str(path)) as c:
        for f in c.decode(video=0):
            if f.time < start:
                continue
            g = f.to_ndarray(format="gray")
            out.append(cv2.resize(g, SHAPE[::-1], interpolation=cv2.INTER_AREA))
            if len(out) == N:
                break
    return out


def med_ms(fn, runs: int) -> float:
    ts = []
    for _ in range(runs):
        t0 = time.process_time()
        fn()
        ts.append(time.process_time() - t0)
    return 1000 * statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--old", default="HEAD", help="git revision of the old moving/field")
    ap.add_argument("--runs", type=int, default=25)
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--method", default="fast", help="the flow (fast, dis-ultrafast, …)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    old_field, old_moving = load_old(args.old)
    from flowdir import moving as new_moving

    cases = []
    with tempfile.TemporaryDirectory() as d:
        for kind in ("still", "object", "car", "pan", "expansion"):
            cases.append((kind, synthetic(kind, Path(d))))
    if not args.no_real and DATA.is_dir():
        for name, start in [
            ("car-detection", 0.5),
            ("car-detection", 6.0),
            ("one-by-one-person-detection", 8.0),
            ("dashcam-solidWhiteRight", 1.0),
        ]:
            p = DATA / f"{name}.mp4"
            if p.exists():
                cases.append((f"real {name.split('-')[0]}@{start:g}s", real(p, start)))

    cols = ["pair", "flow", "old", "new", "new/old", "kinds (new)", "identical"]
    print(
        f"(scene_motion, ms CPU per 640×480 pair, cv2 on 1 thread, median of {args.runs}; "
        f"old = {args.old}; flow = the {args.method} flow itself)"
    )
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    ratios = []
    for name, frames in cases:
        flows = [estimate(a, b, method=args.method, dt=0.04) for a, b in itertools.pairwise(frames)]
        a0, a1 = frames[0], frames[1]
        t_flow = med_ms(lambda: estimate(a0, a1, method=args.method, dt=0.04), args.runs)  # noqa: B023
        old_flows = [old_field.FlowField(f.dx, f.dy, f.dt, f.valid, method=f.method) for f in flows]

        def fresh(frames=frames):
            # read-only copies, as the video sources hand on: each frame's reduction is
            # made on its first pair and reused by the next (no cache carried over runs)
            out = [f.copy() for f in frames]
            for f in out:
                f.flags.writeable = False
            return out

        def run(mod, fl, fr):
            return [mod.scene_motion(a, b, f) for a, b, f in zip(fr, fr[1:], fl, strict=False)]

        to, tn = [], []
        for _ in range(args.runs):  # interleaved: the same load for both
            fo, fn = fresh(), fresh()
            t0 = time.process_time()
            run(old_moving, old_flows, fo)
            to.append(time.process_time() - t0)
            t0 = time.process_time()
            run(new_moving, flows, fn)
            tn.append(time.process_time() - t0)
        o = 1000 * statistics.median(to) / len(flows)
        n = 1000 * statistics.median(tn) / len(flows)
        ratios.append(n / o)
        so, sn = run(old_moving, old_flows, fresh()), run(new_moving, flows, fresh())
        kinds = ",".join(sorted({s.camera.kind for s in sn}))
        same = []
        for a, b in zip(so, sn, strict=True):
            ea, eb = a.evidence, b.evidence
            same.append(
                a.camera.kind == b.camera.kind
                and a.camera.ambiguous == b.camera.ambiguous
                and np.array_equal(ea.mask, eb.mask)
                and np.array_equal(ea.null_residual, eb.null_residual)
                and ea.noise == eb.noise
                and abs(a.camera.dx - b.camera.dx) < 1e-9
            )
        diff = ", ".join(
            f"pair {k}: {a.camera.kind}/{b.camera.kind} "
            f"{int(a.evidence.mask.sum())}/{int(b.evidence.mask.sum())} cells, "
            f"noise {a.evidence.noise:.4f}/{b.evidence.noise:.4f}"
            for k, (a, b, ok) in enumerate(zip(so, sn, same, strict=True))
            if not ok
        )
        row = [name, t_flow, o, n, n / o, kinds, "yes" if all(same) else f"no ({diff})"]
        print(
            "| " + " | ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in row) + " |",
            flush=True,
        )
    print(f"\nmedian new/old over the pair kinds: {statistics.median(ratios):.2f}")


if __name__ == "__main__":
    main()
