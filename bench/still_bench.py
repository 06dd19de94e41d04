"""Still vs moving on compressed video: flowdir.moving against annotations and synthetic truth.

Per real clip (../shared/data/real, never copied here): the share of pairs inside the
annotated still intervals (frame_accurate; ``uncertain`` bins and ±1 frame at interval
edges left out) whose verdict is *still*, the alerts (still-interval pairs called
moving), and the share of annotated moving bins with at least one pair called moving.
Synthetic: still texture scenes (sensor noise, H.264 at CRF 18–35), a frozen clip,
a ×0.8 brightness pulse, a 0.05 px/frame camera drift, and textured objects moving
over a still background (share of pairs where the objects are found).

The verdict of a pair: the kept (Persistence, 2 pairs) mask area ≥ ``min_area`` px²
(full resolution), with ``camera="translation"``: a whole-frame uniform motion is
camera motion, not motion in the scene. Flow: ``method="fast"``.

    .venv/bin/python bench/still_bench.py [--quick] [--png DIR]
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import tempfile
import time
from pathlib import Path

import av
import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "src"))

from _clips import write_clip  # noqa: E402

from flowdir.estimators import estimate  # noqa: E402
from flowdir.evaluate import Texture  # noqa: E402
from flowdir.moving import Persistence, motion_mask  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "real"
MIN_AREA = 100.0  # px² at full resolution: a 10×10 px patch


def decode(path: Path, t_max: float | None = None, scale: float = 1.0):
    out = []
    with av.open(str(path)) as c:
        for f in c.decode(video=0):
            if t_max is not None and f.time > t_max:
                break
            g = f.to_ndarray(format="gray")
            if scale != 1.0:
                g = cv2.resize(g, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            out.append((float(f.time), g))
    return out


def verdicts(frames, *, camera="translation", png=None, png_times=()):
    """Per pair (t0, t1, raw_moving, kept_moving, share)."""
    gate = Persistence(pairs=2, min_area=MIN_AREA)
    rows = []
    for (t0, a), (t1, b) in itertools.pairwise(frames):
        flow = estimate(a, b, method="fast", dt=max(t1 - t0, 1e-3))
        ev = motion_mask(a, b, flow, camera=camera)
        gate.update(ev)
        rows.append((t0, t1, ev.area >= MIN_AREA, gate.moving, ev.share, ev.noise))
        if png is not None and any(abs(t0 - t) < 1e-3 for t in png_times):
            save_overlay(png, t0, a, ev, gate)
    return rows


def save_overlay(png, t0, frame, ev, gate):
    h, w = frame.shape
    rgb = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    raw = ev.full_mask((h, w))
    kept = np.repeat(np.repeat(gate.kept, ev.step, 0), ev.step, 1)[:h, :w]
    rgb[raw] = (0.5 * rgb[raw] + [0, 0, 127]).astype(np.uint8)  # raw: red
    rgb[kept] = (0.5 * rgb[kept] + [0, 127, 0]).astype(np.uint8)  # kept: green
    cv2.putText(
        rgb,
        f"t={t0:.2f} noise={ev.noise:.2f} kept={gate.area:.0f}px2 "
        + ("MOVING" if gate.moving else "still"),
        (5, 20),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.5,
        (0, 255, 255),
        1,
    )
    png.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(png / f"{png.name}_{t0:07.2f}.png"), rgb)


def score_real(name: str, rows, ann, fps: float):
    eps = 1.0 / fps + 1e-6
    unc = [(b["t0"], b["t1"]) for b in ann["bins"] if b["state"] == "uncertain"]
    still = ann["still_intervals"]["frame_accurate"]

    def in_unc(t0, t1):
        return any(t0 < u1 and t1 > u0 for u0, u1 in unc)

    s_rows = [
        r
        for r in rows
        if any(a + eps <= r[0] and r[1] < b - eps for a, b in still) and not in_unc(r[0], r[1])
    ]
    mv_bins = [b for b in ann["bins"] if b["state"] == "moving"]
    det = sum(any(r[3] for r in rows if b["t0"] <= r[0] and r[1] < b["t1"] + eps) for b in mv_bins)
    return {
        "case": name,
        "pairs": len(s_rows),
        "still_raw": np.mean([not r[2] for r in s_rows]) if s_rows else float("nan"),
        "still": np.mean([not r[3] for r in s_rows]) if s_rows else float("nan"),
        "alerts": sum(r[3] for r in s_rows),
        "moving_bins_found": f"{det}/{len(mv_bins)}",
        "noise": float(np.median([r[5] for r in rows])),
    }


def synthetic(tmp: Path, kind: str, crf: int, *, n=30, shape=(240, 320), seed=0):
    """Frames of a synthetic clip after H.264 at ``crf``; returns (frames, truth_boxes)."""
    rng = np.random.default_rng(seed)
    bg = Texture.random(seed, std=30.0)
    h, w = shape
    imgs, boxes = [], []
    fg = [Texture.random(seed + 10 + i, mean=150.0, std=40.0) for i in range(3)]
    yy, xx = np.mgrid[0:h, 0:w]
    for k in range(n):
        off = (0.05 * k, 0.0) if kind == "drift" else (0.0, 0.0)
        img = bg.render(shape, offset=off).astype(np.float64)
        kb = []
        if kind == "objects":
            for i, (size, v, x0, y0) in enumerate(
                [(20, (3, 0), 20, 40), (40, (-2, 1), 250, 60), (60, (0, -4), 120, 170)]
            ):
                cx, cy = x0 + v[0] * k, y0 + v[1] * k
                m = (np.abs(xx - cx) < size / 2) & (np.abs(yy - cy) < size / 2)
                img = np.where(m, fg[i].render(shape, offset=(-v[0] * k, -v[1] * k)), img)
                kb.append(m)
        if kind == "pulse" and k % 10 == 5:
            img = img * 0.8
        if kind != "frozen" or k == 0:
            img = img + rng.normal(0, 2.0, shape)
        else:
            img = imgs[0]
        imgs.append(img)
        boxes.append(kb)
    path = write_clip(tmp / f"{kind}_{crf}.mp4", imgs, [k / 25 for k in range(n)], crf=crf)
    return decode(path), boxes


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "--quick", action="store_true", help="real clips at half size, 30 s of one-by-one"
    )
    ap.add_argument("--png", type=Path, help="save mask overlays here")
    ap.add_argument("--skip-real", action="store_true")
    args = ap.parse_args()
    table = []
    t_start = time.perf_counter()
    if not args.skip_real and DATA.is_dir():
        for clip, t_max, pngs in [
            ("car-detection", None, (2.0, 6.0, 16.0)),
            ("one-by-one-person-detection", 30.0 if args.quick else 60.0, (3.0, 7.0, 21.0)),
        ]:
            ann = json.loads((DATA / f"{clip}.json").read_text())
            fr = decode(DATA / f"{clip}.mp4", t_max, 0.5 if args.quick else 1.0)
            png = None if args.png is None else args.png / clip.split("-")[0]
            rows = verdicts(fr, png=png, png_times=pngs)
            table.append(score_real(clip, rows, ann, ann["decode"]["fps"]))
        fr = decode(DATA / "dashcam-solidWhiteRight.mp4", 2.0, 0.5 if args.quick else 1.0)
        for cam in (None, "translation"):
            png = None if args.png is None else args.png / f"dashcam{cam or ''}"
            rows = verdicts(fr, camera=cam, png=png, png_times=(1.0,))
            table.append(
                {
                    "case": f"dashcam camera={cam}",
                    "pairs": len(rows),
                    "still": np.mean([not r[3] for r in rows]),
                    "alerts": "-",
                    "moving_bins_found": "(moving camera)",
                    "noise": float(np.median([r[5] for r in rows])),
                }
            )
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for kind in ("still", "frozen", "pulse", "drift", "objects"):
            for crf in (18, 23, 28, 35):
                fr, _boxes = synthetic(tmp, kind, crf, n=20 if args.quick else 30)
                rows = verdicts(fr)
                if kind == "objects":
                    table.append(
                        {
                            "case": f"objects crf{crf}",
                            "pairs": len(rows),
                            "still": np.mean([not r[3] for r in rows]),
                            "alerts": "-",
                            "moving_bins_found": f"{sum(r[3] for r in rows)}/{len(rows)} pairs",
                            "noise": float(np.median([r[5] for r in rows])),
                        }
                    )
                else:
                    table.append(
                        {
                            "case": f"{kind} crf{crf}",
                            "pairs": len(rows),
                            "still_raw": np.mean([not r[2] for r in rows]),
                            "still": np.mean([not r[3] for r in rows]),
                            "alerts": sum(r[3] for r in rows),
                            "moving_bins_found": "-",
                            "noise": float(np.median([r[5] for r in rows])),
                        }
                    )
    cols = ["case", "pairs", "still_raw", "still", "alerts", "moving_bins_found", "noise"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for r in table:
        cells = []
        for c in cols:
            v = r.get(c, "-")
            cells.append(f"{v:.3f}" if isinstance(v, float) else str(v))
        print("| " + " | ".join(cells) + " |")
    print(f"({time.perf_counter() - t_start:.0f} s)")


if __name__ == "__main__":
    main()
