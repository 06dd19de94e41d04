"""CPU cost of the motion evidence + camera decision per 640×480 pair, old vs new.

Per pair kind (synthetic 640×480 H.264 frames: still, small object, car filling the
view, pan, dashcam-like expansion; and frames of ``../shared/data/real/*.mp4`` when
present, resized to 640×480), the CPU time (``time.process_time``, OpenBLAS workers included;
``cv2.setNumThreads(1)``, median over ``--runs``) of

* ``fast``: the ``fast`` flow of the pair (the reference: the budget is a fraction of it),
* ``mask``: ``motion_mask(camera="translation")``,
* ``scene``: ``scene_motion(...)`` + ``FlowField.statistics(moving=…, camera=…)``,

for ``scene_motion`` of an older commit (``--old``, default HEAD: ``git show`` of its
``moving.py`` and ``field.py``, loaded as private modules) and of the working tree,
called as the video pipeline does: each frame is the second of one pair and the first
of the next (``scene new`` reuses its reduced frames across pairs). Old and new run
interleaved in the same process, on the same frames and flows.

    .venv/bin/python bench/scene_cost.py [--old REV] [--runs 25] [--no-real]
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
    """moving.py and field.py of ``rev`` as flowdir._old_field / flowdir._old_moving."""
    mods = {}
    for name in ("field", "moving"):
        src = subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{rev}:src/flowdir/{name}.py"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        src = src.replace("from .field import", "from ._old_field import")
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

    cols = ["pair", "fast", "mask", "old", "new", "old×fast", "new×fast", "new/old", "kinds"]
    print(f"(ms CPU per 640×480 pair, cv2 on 1 thread, median of {args.runs}; old = {args.old})")
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for name, frames in cases:
        flows = [estimate(a, b, method="fast", dt=0.04) for a, b in itertools.pairwise(frames)]
        pairs = list(zip(frames, frames[1:], flows, strict=False))
        a0, a1, f0 = pairs[0]
        t_fast = med_ms(lambda: estimate(a0, a1, method="fast", dt=0.04), args.runs)  # noqa: B023
        t_mask = med_ms(
            lambda: new_moving.motion_mask(a0, a1, f0, camera="translation"),  # noqa: B023
            args.runs,
        )

        old_pairs = [
            (a, b, old_field.FlowField(f.dx, f.dy, f.dt, f.valid, method=f.method))
            for a, b, f in pairs
        ]

        def run_old(old_pairs=old_pairs):
            for a, b, f in old_pairs:
                sm = old_moving.scene_motion(a, b, f)
                f.statistics(
                    moving=sm.evidence.mask,
                    moving_step=sm.evidence.step,
                    camera=sm.camera,
                    sample=2,
                )

        def run_new(pairs=pairs):
            for a, b, f in pairs:
                sm = new_moving.scene_motion(a, b, f)
                f.statistics(
                    moving=sm.evidence.mask,
                    moving_step=sm.evidence.step,
                    camera=sm.camera,
                    sample=2,
                )

        to, tn = [], []
        for _ in range(args.runs):  # interleaved: the same load for both
            t0 = time.process_time()
            run_old()
            to.append(time.process_time() - t0)
            t0 = time.process_time()
            run_new()
            tn.append(time.process_time() - t0)
        o = 1000 * statistics.median(to) / len(pairs)
        n = 1000 * statistics.median(tn) / len(pairs)
        ko = [old_moving.scene_motion(a, b, f).camera.kind for a, b, f in old_pairs]
        kn = [new_moving.scene_motion(a, b, f).camera.kind for a, b, f in pairs]
        kinds = ",".join(sorted(set(kn))) + ("" if ko == kn else f" (old {','.join(ko)})")
        row = [name, t_fast, t_mask, o, n, o / t_fast, n / t_fast, n / o, kinds]
        print(
            "| " + " | ".join(f"{v:.2f}" if isinstance(v, float) else str(v) for v in row) + " |",
            flush=True,
        )


if __name__ == "__main__":
    main()
