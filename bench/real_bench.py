"""Still verdict, objects and line counts on real annotated clips and synthetic scenes (issue 12).

Everything goes through the product's CLI (``flowdir video … --json --objects --counts
--events --out``), method ``fast``, whole processes, so the numbers are what a user gets.

Target groups (one table each, target beside each number):

* **Still** — synthetic still scenes (static texture + noise, a frozen frame, a
  brightness pulse) H.264 at CRF 18/23/28/35, and the real clips' annotated still
  intervals (``frame_accurate``, ``uncertain`` bins left out, the annotation's ±1
  frame left out at both edges: the pairs from its first still frame + 1 to the
  pair ending 1 frame before the frame where motion resumes, see
  :func:`still_intervals`): ≥ 98 % of pairs with no direction, no object rows, 0
  alerts (alerts whose span overlaps the interval; a per-object alert with no end
  ends with its track). The alerts table also counts them against the annotated
  frames exactly.
* **Synthetic objects** — :meth:`flowdir.objects.synthetic.ObjectScene.standard` (four
  objects, lines V and H) at CRF 18/23/28/35, scored from the objects file by
  :func:`flowdir.objects.synthetic.score`: per-object median direction error ≤ 2°,
  speed ≤ 3 %, line counts exact, ≤ 1 id switch per 100 object-pairs. The rows'
  ``direction_deg``/``speed`` are scored: the object's velocity as a user reads it
  (its track's over the last 0.3 s); the rows' ``pair_direction_deg``/``pair_speed``
  (one pair's flow alone) are shown beside them for information.
* **Real clips** — line counts within 20 % of the annotations (a 0 must be 0);
  coverage ≥ 60 % of annotated moving things (an object row of the pair at the
  annotated frame whose box holds the thing's centre and is at most 8× its box) with
  median direction error ≤ 20°; 0 alerts in still intervals (car park ``--expect
  90±45``, people ``--expect 0±45``). Dashcam: camera kind share (forward) and
  share of pairs reported still (≈ 0).
* **Cost** — ``--objects`` with two lines vs the same run with ``--no-objects`` (no
  lines), interleaved whole processes ×3: throughput ratio ≥ 0.8 (640×480 synthetic
  and the car park).

Run:  .venv/bin/python bench/real_bench.py [--quick] [--data ../shared/data/real]
      [--out bench/results/real_bench.md]
``--quick``: CRF 18 and 35 only, one-by-one to 30 s, dashcam to 3 s, cost ×1 on
fewer frames (a few minutes); the full run takes about 10–15 min on a shared machine.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from flowdir.evaluate import Texture
from flowdir.objects.lines import CountingLine
from flowdir.objects.synthetic import ObjectScene, score, write_clip

ROOT = Path(__file__).resolve().parent.parent
FLOWDIR = [sys.executable, "-m", "flowdir"]
METHOD = "fast"
OK, NO = "✓", "✗"


# ---------------------------------------------------------------- running the CLI


def flowdir_video(src: Path, args: list[str], tmp: Path, tag: str) -> dict[str, Any]:
    """Run ``flowdir video`` with every output; return summary, rows, objects, events."""
    files = {k: tmp / f"{tag}_{k}.csv" for k in ("rows", "objects", "events", "counts")}
    cmd = [
        *FLOWDIR,
        "video",
        str(src),
        "--method",
        METHOD,
        "--json",
        "--quiet",
        "--out",
        str(files["rows"]),
        "--events",
        str(files["events"]),
        *args,
    ]
    if "--no-objects" not in args:
        cmd += ["--objects", str(files["objects"])]
        if "--line" in args:
            cmd += ["--counts", str(files["counts"])]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    if p.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} → {p.returncode}\n{p.stderr[-2000:]}")
    out = {"summary": json.loads(p.stdout), "wall": wall, "cmd": cmd}
    for k, f in files.items():
        out[k] = list(csv.DictReader(f.open())) if f.exists() else []
    return out


def fnum(v: str | None) -> float | None:
    return None if v in (None, "") else float(v)


def frame_rows(run: dict[str, Any]) -> list[dict[str, Any]]:
    return [r for r in run["rows"] if r["scope"] == "frame"]


def spans(run: dict[str, Any]) -> list[tuple[float, float, str]]:
    """Every alert's (start, end, kind): an open per-object alert ends with its track,
    an open frame alert at the clip's end."""
    t_end = {int(t["id"]): t["t_end"] for t in run["summary"].get("tracks", [])}
    clip_end = max([float(r["t"]) + float(r["dt"]) for r in run["rows"]] or [math.inf])
    out = []
    for e in run["events"]:
        s, end = float(e["start"]), fnum(e["end"])
        tid = e.get("track_id") or ""
        if end is None:
            end = t_end.get(int(tid), clip_end) if tid else clip_end
        out.append((s, end, f"track {tid}" if tid else e["scope"]))
    return out


def n_alerts(run: dict[str, Any]) -> int:
    s = run["summary"]
    return int(s.get("alerts", 0)) + int(s.get("object_alerts", 0))


def heading_counts(run: dict[str, Any]) -> dict[str, dict[float, int]]:
    return {
        ln["name"]: {float(c["heading_deg"]): int(c["count"]) for c in ln["crossings"]}
        for ln in run["summary"].get("lines", [])
    }


def angdiff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def mark(ok: bool) -> str:
    return OK if ok else NO


def table(title: str, head: list[str], rows: list[list[Any]]) -> str:
    s = [f"### {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    s += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(s) + "\n"


# ---------------------------------------------------------------- synthetic still scenes


def still_clip(kind: str, crf: int, tmp: Path, *, n: int = 50, fps: float = 25.0) -> Path:
    """320×240 still scenes: ``noise`` (static texture + σ 2 noise per frame), ``frozen``
    (one frame repeated), ``pulse`` (noise, and a +10 % brightness pulse for two frames
    every second, like a keyframe/auto-exposure pulse)."""
    rng = np.random.default_rng(crf)
    bg = Texture.random(7).render((240, 320)).astype(np.float64)
    frames = []
    for k in range(n):
        if kind == "frozen":
            frames.append(bg)
            continue
        img = bg + rng.normal(0.0, 2.0, bg.shape)
        if kind == "pulse" and k % int(fps) in (0, 1):
            img = img * 1.10 + 3.0
        frames.append(img)
    return write_clip(tmp / f"still_{kind}_{crf}.mp4", frames, [k / fps for k in range(n)], crf=crf)


def bench_still_synthetic(crfs: list[int], tmp: Path) -> list[list[Any]]:
    rows = []
    args = ["--expect", "0±10", "--line", "M=0,120,319,120"]
    for kind in ("noise", "frozen", "pulse"):
        for crf in crfs:
            r = flowdir_video(still_clip(kind, crf, tmp), args, tmp, f"still_{kind}_{crf}")
            fr = frame_rows(r)
            nodir = sum(1 for x in fr if x["direction_deg"] == "") / max(len(fr), 1)
            rows.append(
                still_row(
                    f"synthetic {kind}, CRF {crf}", len(fr), nodir, len(r["objects"]), n_alerts(r)
                )
            )
    return rows


def still_row(name: str, pairs: int, nodir: float, objs: int, alerts: int) -> list[Any]:
    ok = nodir >= 0.98 and objs == 0 and alerts == 0
    return [name, pairs, f"{100 * nodir:.1f} % (≥ 98 %)", f"{objs} (0)", f"{alerts} (0)", mark(ok)]


# ---------------------------------------------------------------- synthetic objects


def bench_objects_synthetic(crfs: list[int], tmp: Path) -> list[list[Any]]:
    scene = ObjectScene.standard()
    lines = scene.standard_lines()
    out = []
    for crf in crfs:
        path = scene.write(tmp / f"objects_{crf}.mp4", crf=crf)
        args = [a for ln in lines for a in ("--line", line_arg(ln))]
        r = flowdir_video(path, args, tmp, f"objects_{crf}")
        sc = score_run(scene, lines, r)
        d = max(sc["direction_err"].values(), default=math.inf)
        sp = max(sc["speed_err"].values(), default=math.inf)
        td = max(sc["track_direction_err"].values(), default=math.inf)
        ts = max(sc["track_speed_err"].values(), default=math.inf)
        sw = sc["switches_per_100"]
        # the same rows' own pair velocity (pair_speed, pair_direction_deg): information
        pr = {
            **r,
            "objects": [
                {**o, "speed": o["pair_speed"], "direction_deg": o["pair_direction_deg"]}
                for o in r["objects"]
            ],
        }
        pc = score_run(scene, lines, pr)
        pd = max(pc["direction_err"].values(), default=math.inf)
        ps = max(pc["speed_err"].values(), default=math.inf)
        ok = d <= 2 and sp <= 0.03 and sc["counts_exact"] and sw <= 1
        got = " ".join(f"{k} {v[0]}/{v[1]}" for k, v in sc["counts"].items())
        true = " ".join(f"{k} {v[0]}/{v[1]}" for k, v in sc["true_counts"].items())
        out.append(
            [
                f"CRF {crf}",
                f"{d:.2f}° (≤ 2°)",
                f"{100 * sp:.1f} % (≤ 3 %)",
                f"{td:.2f}° / {100 * ts:.1f} %",
                f"{pd:.2f}° / {100 * ps:.1f} %",
                f"{got} (truth {true}) {mark(sc['counts_exact'])}",
                f"{sw:.2f} (≤ 1)",
                f"{sc['missed']}/{sc['object_pairs']}",
                mark(ok),
            ]
        )
    return out


def line_arg(ln: CountingLine) -> str:
    return f"{ln.name}={ln.x1:g},{ln.y1:g},{ln.x2:g},{ln.y2:g}"


def score_run(scene: ObjectScene, lines: list[CountingLine], r: dict[str, Any]) -> dict[str, Any]:
    """The CLI's objects file and summary as :func:`score` wants them: per pair the rows
    (detections of confirmed tracks), the tracks (position, id; the summary's track
    direction and speed), counts by the lines' headings."""
    n = scene.n - 1
    tracks = {int(t["id"]): t for t in r["summary"].get("tracks", [])}
    dets: list[list[Any]] = [[] for _ in range(n)]
    trs: list[list[Any]] = [[] for _ in range(n)]
    for o in r["objects"]:
        k = int(o["pair"])
        if not 0 <= k < n:
            continue
        c = (float(o["cx"]), float(o["cy"]))
        dets[k].append(
            SimpleNamespace(
                centroid=c, direction=float(o["direction_deg"]), speed=float(o["speed"])
            )
        )
        t = tracks.get(int(o["id"]), {})
        trs[k].append(
            SimpleNamespace(
                position=c,
                id=int(o["id"]),
                flow_direction=float(t.get("direction_deg", math.nan)),
                speed=float(t.get("speed", math.nan)),
            )
        )
    hc = heading_counts(r)
    counts = {}
    for ln in lines:
        h0, h1 = ln.headings()
        got = hc.get(ln.name, {})
        counts[ln.name] = (count_at(got, h0), count_at(got, h1))
    return score(scene, dets, trs, counts, lines)


def count_at(got: dict[float, int], heading: float) -> int:
    return sum(c for h, c in got.items() if angdiff(h, heading) < 1.0)


# ---------------------------------------------------------------- real clips


@dataclasses.dataclass
class Clip:
    name: str
    file: str
    args: list[str]
    end: float | None = None  # analysed span (None: the whole clip)


def real_clips(quick: bool) -> list[Clip]:
    return [
        Clip("car park", "car-detection", ["--expect", "90±45", "--line", "L1=0,216,767,216"]),
        Clip(
            "one-by-one",
            "one-by-one-person-detection",
            ["--expect", "0±45", "--line", "A=0,300,560,300", "--line", "B=620,431,620,0"],
            30.0 if quick else 60.0,
        ),
    ]


def annotation_heading(p1: list[float], p2: list[float], direction: str) -> float:
    """Heading (right-ccw) of a crossing ``a->b`` (left → right of P1→P2 on screen) or ``b->a``."""
    dx, dy = p2[0] - p1[0], p2[1] - p1[1]
    h = math.degrees(math.atan2(-dx, -dy))  # the right-hand normal (−dy, dx), y down
    return h if direction == "a->b" else (h + 360.0) % 360.0 - 180.0


def true_counts(ann: dict[str, Any], end: float | None) -> dict[str, dict[float, int]]:
    """Per line (by its letter/name before the first space) heading → crossings before ``end``."""
    out = {}
    for ln in ann["lines"]:
        name = ln["name"].split()[0]
        hs = {annotation_heading(ln["p1"], ln["p2"], d): 0 for d in ("a->b", "b->a")}
        for c in ln["crossings"]:
            if end is None or c["t_cross_s"] < end:
                hs[annotation_heading(ln["p1"], ln["p2"], c["direction"])] += 1
        out[name] = hs
    return out


def still_intervals(
    ann: dict[str, Any], fps: float, end: float | None, *, slack: int = 1
) -> list[tuple[float, float]]:
    """The ``frame_accurate`` still intervals as pair-time ranges ``(lo, hi)``: a pair
    [t, t + dt] is still when ``lo ≤ t`` and ``t + dt ≤ hi``; cut at ``end``.

    An interval [a, b) runs from its first still frame a to the first frame b where
    something moves again, so its still pairs are those from a to b − 1 frame (the
    pair ending at frame b moves). The annotation puts first and last visible frames
    at ±1 frame: ``slack`` frames come off each edge of that pair range (1: from
    a + 1 frame to b − 2 frames; 0: the annotated frames exactly).
    """
    f = 1.0 / fps
    out = []
    for a, b in ann["still_intervals"]["frame_accurate"]:
        lo, hi = a + slack * f, b - (1 + slack) * f
        if end is not None:
            hi = min(hi, end)
        if hi - lo >= f - 1e-9:
            out.append((lo, hi))
    return out


def uncertain_bins(ann: dict[str, Any]) -> list[tuple[float, float]]:
    return [(b["t0"], b["t1"]) for b in ann["bins"] if b.get("state") == "uncertain"]


def still_pairs(run, ivals, unc, eps=1e-6) -> list[dict[str, Any]]:
    """Frame rows of pairs inside a still range (:func:`still_intervals`), off uncertain bins."""
    out = []
    for r in frame_rows(run):
        t, t2 = float(r["t"]), float(r["t"]) + float(r["dt"])
        if any(a - eps <= t and t2 <= b + eps for a, b in ivals) and not any(
            t < u1 and t2 > u0 for u0, u1 in unc
        ):
            out.append(r)
    return out


def overlapping(
    alerts: list[tuple[float, float, str]], ranges: list[tuple[float, float]]
) -> list[tuple[float, float, str]]:
    """The alerts (start, end, kind) whose span overlaps a still range."""
    return [(s, e, k) for s, e, k in alerts if any(s < hi and e > lo for lo, hi in ranges)]


def coverage(run: dict[str, Any], ann: dict[str, Any], end: float | None):
    """Annotated things (moving bins, not shadows) and whether an object row covers them:
    returns a list of (kind, covered, direction error or None)."""
    by_pair: dict[int, list[dict[str, Any]]] = {}
    times = {}
    for r in frame_rows(run):
        times[int(r["frame"])] = (float(r["t"]), float(r["dt"]))
    for o in run["objects"]:
        by_pair.setdefault(int(o["frame"]), []).append(o)
    out = []
    for b in ann["bins"]:
        if b.get("state") != "moving" or (end is not None and b["t0"] >= end):
            continue
        for th in b.get("objects", []):
            if th.get("motion") == "shadow" or not th.get("bbox_xywh"):
                continue
            x, y, w, h = th["bbox_xywh"]
            cx, cy, area = x + w / 2, y + h / 2, w * h
            tf = th["bbox_frame_t"]
            # the pair starting at the annotated frame, or the one ending at it
            frames = [
                k for k, (t, dt) in times.items() if abs(t - tf) < 1e-3 or abs(t + dt - tf) < 1e-3
            ]
            best = None
            for k in frames:
                for o in by_pair.get(k, []):
                    ox, oy, ow, oh = (float(o[c]) for c in ("x", "y", "w", "h"))
                    if ox <= cx <= ox + ow and oy <= cy <= oy + oh and ow * oh <= 8 * area:
                        dist = math.hypot(float(o["cx"]) - cx, float(o["cy"]) - cy)
                        if best is None or dist < best[0]:
                            best = (dist, o)
            true_dir = th.get("direction_measured_deg", th.get("direction_deg"))
            kind = "translating" if true_dir is not None else "in place"
            err = None
            if best is not None and true_dir is not None and best[1]["direction_deg"] != "":
                err = angdiff(float(best[1]["direction_deg"]), float(true_dir))
            out.append((kind, best is not None, err))
    return out


def bench_real(data: Path, tmp: Path, quick: bool):
    still_rows, count_rows, cover_rows, alert_rows, runs = [], [], [], [], {}
    for c in real_clips(quick):
        ann = json.loads((data / f"{c.file}.json").read_text())
        fps = float(ann["decode"]["fps"])
        extra = [] if c.end is None else ["--end", str(c.end)]
        r = flowdir_video(data / f"{c.file}.mp4", [*c.args, *extra], tmp, c.file)
        runs[c.name] = r
        ivals, unc = still_intervals(ann, fps, c.end), uncertain_bins(ann)
        sp = still_pairs(r, ivals, unc)
        frames = {int(x["frame"]) for x in sp}
        nodir = sum(1 for x in sp if x["direction_deg"] == "") / max(len(sp), 1)
        objs = sum(1 for o in r["objects"] if int(o["frame"]) in frames)
        al = overlapping(spans(r), ivals)
        exact = overlapping(spans(r), still_intervals(ann, fps, c.end, slack=0))
        still_rows.append(still_row(f"{c.name} still intervals", len(sp), nodir, objs, len(al)))
        alert_rows.append(
            [
                c.name,
                " ".join(c.args[:2]),
                n_alerts(r),
                f"{len(al)} (0)",
                f"{len(exact)}",
                "; ".join(f"{k} {s:.2f}–{e:.2f}" for s, e, k in exact) or "—",
                mark(not al),
            ]
        )
        truth, got = true_counts(ann, c.end), heading_counts(r)
        for name, hs in truth.items():
            for h, n in sorted(hs.items()):
                g = count_at(got.get(name, {}), h)
                ok = g == 0 if n == 0 else abs(g - n) <= 0.2 * n
                count_rows.append(
                    [c.name, f"{name} heading {h:+.0f}°", g, f"{n} (±20 %)", mark(ok)]
                )
        cov = coverage(r, ann, c.end)
        for kinds, label in (
            (("translating",), "translating"),
            (("translating", "in place"), "all"),
        ):
            sel = [x for x in cov if x[0] in kinds]
            if not sel:
                continue
            share = sum(x[1] for x in sel) / len(sel)
            errs = [x[2] for x in sel if x[2] is not None]
            med = statistics.median(errs) if errs else math.nan
            judged = label == "translating"
            ok = share >= 0.6 and med <= 20
            cover_rows.append(
                [
                    c.name,
                    label,
                    len(sel),
                    f"{100 * share:.0f} % (≥ 60 %)",
                    f"{med:.1f}° (≤ 20°)" if errs else "—",
                    mark(ok) if judged else "(info)",
                ]
            )
    return still_rows, count_rows, cover_rows, alert_rows, runs


def bench_dashcam(data: Path, tmp: Path, quick: bool) -> list[list[Any]]:
    args = ["--end", "3"] if quick else []
    r = flowdir_video(data / "dashcam-solidWhiteRight.mp4", args, tmp, "dashcam")
    fr = frame_rows(r)
    n = max(len(fr), 1)
    kinds: dict[str, int] = {}
    for x in fr:
        kinds[x["camera_kind"] or "null"] = kinds.get(x["camera_kind"] or "null", 0) + 1
    fwd = kinds.get("forward", 0) / n
    still = sum(1 for x in fr if x["still"].lower() == "true") / n
    mode = max(kinds, key=kinds.get) if kinds else "—"
    dist = ", ".join(
        f"{k} {100 * v / n:.0f} %" for k, v in sorted(kinds.items(), key=lambda kv: -kv[1])
    )
    return [
        [
            "dashcam camera kind",
            len(fr),
            f"forward {100 * fwd:.0f} % (most common, ≥ 50 %); {dist}",
            mark(mode == "forward" and fwd >= 0.5),
        ],
        [
            "dashcam pairs reported still",
            len(fr),
            f"{100 * still:.1f} % (≤ 2 %)",
            mark(still <= 0.02),
        ],
    ]


# ---------------------------------------------------------------- cost


def timed(cmd: list[str]) -> tuple[float, float]:
    """Wall and CPU (user + sys of the child) seconds of one whole process."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} → {p.returncode}\n{p.stderr[-2000:]}")
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def bench_cost(data: Path, tmp: Path, quick: bool) -> list[list[Any]]:
    s = ObjectScene.standard(n=48 if quick else 96)
    objs = tuple(
        dataclasses.replace(
            o, w=o.w * 2, h=o.h * 2, x0=o.x0 * 2, y0=o.y0 * 2, vx=o.vx * 2, vy=o.vy * 2
        )
        for o in s.objects
    )
    big = dataclasses.replace(s, size=(480, 640), objects=objs)
    syn = big.write(tmp / "cost_640.mp4", crf=23)
    reps = 1 if quick else 3
    cases = [
        (
            "synthetic 640×480",
            syn,
            ["--line", "V=400,0,400,479", "--line", "H=0,400,639,400"],
            big.n - 1,
            [],
        ),
        (
            "car park",
            data / "car-detection.mp4",
            ["--line", "L1=0,216,767,216", "--line", "L2=384,0,384,431"],
            None,
            ["--max-frames", "60" if quick else "150"],
        ),
    ]
    out = []
    for name, src, lines, _, lim in cases:
        base = [*FLOWDIR, "video", str(src), "--method", METHOD, "--quiet", "--json", *lim]
        a_cmd = [*base, *lines, "--objects", str(tmp / "cost_obj.csv")]
        b_cmd = [*base, "--no-objects"]
        a, b = [], []
        timed(b_cmd)  # warm-up (page cache, imports)
        for _ in range(reps):
            a.append(timed(a_cmd))
            b.append(timed(b_cmd))
        pairs = json.loads(subprocess.run(a_cmd, capture_output=True, text=True, cwd=ROOT).stdout)[
            "pairs"
        ]
        wall_ratio = statistics.median(y[0] / x[0] for x, y in zip(a, b, strict=True))
        cpu_ratio = statistics.median(y[1] / x[1] for x, y in zip(a, b, strict=True))
        ta, tb = statistics.median(x[0] for x in a), statistics.median(x[0] for x in b)
        out.append(
            [
                name,
                pairs,
                f"{pairs / ta:.1f} / {pairs / tb:.1f}",
                f"{wall_ratio:.2f} (≥ 0.8)",
                f"{cpu_ratio:.2f}",
                reps,
                mark(wall_ratio >= 0.8),
            ]
        )
    return out


# ---------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "real")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "real_bench.md")
    ap.add_argument("--skip", nargs="*", default=[], choices=["still", "objects", "real", "cost"])
    a = ap.parse_args()
    crfs = [18, 35] if a.quick else [18, 23, 28, 35]
    t0 = time.perf_counter()
    parts = [
        f"# real_bench ({'quick' if a.quick else 'full'}, method {METHOD})",
        "",
        f"`{' '.join(['.venv/bin/python bench/real_bench.py', *sys.argv[1:]])}` — "
        f"{time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores (shared), git "
        + subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
        ).stdout.strip()
        + " + working tree",
        "",
    ]
    have_data = a.data.is_dir()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        still_head = ["scene", "pairs", "no direction", "object rows", "alerts", ""]
        if "still" not in a.skip:
            rows = bench_still_synthetic(crfs, tmp)
            real = None
            if have_data and "real" not in a.skip:
                real = bench_real(a.data, tmp, a.quick)
                rows += real[0]
            parts.append(
                table("Still (synthetic still scenes; real still intervals)", still_head, rows)
            )
            print(parts[-1], flush=True)
        if "objects" not in a.skip:
            parts.append(
                table(
                    "Synthetic multi-object scenes (ObjectScene.standard, 320×240, lines V, H)",
                    [
                        "CRF",
                        "direction err (worst obj, median)",
                        "speed err (worst)",
                        "track dir / speed err",
                        "one pair's dir / speed err (info)",
                        "counts (heading 0/1)",
                        "id switches /100",
                        "missed",
                        "",
                    ],
                    bench_objects_synthetic(crfs, tmp),
                )
            )
            print(parts[-1], flush=True)
        if have_data and "real" not in a.skip:
            if "still" in a.skip:
                real = bench_real(a.data, tmp, a.quick)
                parts.append(table("Still (real still intervals)", still_head, real[0]))
            _, counts, cover, alerts, _ = real
            parts.append(
                table("Real clips: line counts", ["clip", "line", "got", "annotated", ""], counts)
            )
            parts.append(
                table(
                    "Real clips: objects covering annotated moving things",
                    ["clip", "things", "n", "covered", "median direction err", ""],
                    cover,
                )
            )
            parts.append(
                table(
                    "Real clips: alerts in annotated still intervals",
                    [
                        "clip",
                        "expect",
                        "alerts (all)",
                        "in still intervals (±1 frame)",
                        "in still intervals (annotated frames exactly)",
                        "which (exactly)",
                        "",
                    ],
                    alerts,
                )
            )
            parts.append(
                table(
                    "Dashcam (moving camera)",
                    ["check", "pairs", "value", ""],
                    bench_dashcam(a.data, tmp, a.quick),
                )
            )
            print("\n".join(parts[-5 if "still" in a.skip else -4 :]), flush=True)
        elif not have_data:
            parts.append(f"(no real clips at {a.data}: real-clip tables skipped)\n")
        if "cost" not in a.skip:
            if have_data:
                parts.append(
                    table(
                        "Cost: --objects + two lines vs --no-objects (whole processes)",
                        [
                            "clip",
                            "pairs",
                            "pairs/s objects / none",
                            "throughput ratio (wall, median)",
                            "CPU ratio",
                            "runs",
                            "",
                        ],
                        bench_cost(a.data, tmp, a.quick),
                    )
                )
                print(parts[-1], flush=True)
    parts.append(f"\n({time.perf_counter() - t0:.0f} s)\n")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text("\n".join(parts))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
