"""Accuracy and speed of every flowdir method on Middlebury, other data sets, synthetic pairs.

``--data DIR`` (repeatable, or a comma-separated list) names data sets in Middlebury,
Sintel (``<pair>/frame0.png, frame1.png, flow.flo``) or KITTI (``image_2/``,
``flow_occ/``) layout (:func:`flowdir.evaluate.load_dataset`); without it Middlebury is
found automatically. The presets' raw OpenCV counterparts (dis-fast, dis-medium,
deepflow) are always measured beside them.

Prints one Markdown table per dataset (mean EPE px, mean AE °, direction error °,
median ms per pair, time as a multiple of raw DIS fast) and checks the presets'
targets. Times are judged as ratios to the raw OpenCV baselines measured in the
same run, scaled by the data README's figures (DIS fast 7.6 ms, DIS medium 31 ms,
DeepFlow 865 ms), because the machine is shared.

    python bench/accuracy.py                      # everything, 3 timed runs per pair
    python bench/accuracy.py --methods fast,balanced,accurate,dis-fast,dis-medium,deepflow
    python bench/accuracy.py --repeat 5 --write-measured   # refresh 'flowdir methods'
    python bench/accuracy.py --data ../shared/data/sintel-large --methods fast,balanced,accurate
    python bench/accuracy.py --methods fast,dis-fast --no-synthetic --repeat 5 --cpu  # CPU ms
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from flowdir import estimators, evaluate

TARGETS = {
    # preset: (EPE px, baseline, README ms of the baseline, target ms)
    "fast": (0.60, "dis-fast", 7.6, 10.0),
    "balanced": (0.40, "dis-medium", 31.0, 60.0),
    "accurate": (0.25, "deepflow", 865.0, 2000.0),
}
# preset: (raw counterpart, largest allowed ratio of mean EPEs) on large-motion data
LARGE_TARGETS = {"fast": ("dis-fast", 1.0), "balanced": ("dis-medium", 1.0),
                 "accurate": ("deepflow", 0.8)}  # fmt: skip
PAIR_TOLERANCE = 1.10  # no pair more than 10% worse than the raw counterpart
REACH_SHIFTS = (16, 24, 32, 48, 64, 96, 128, 160, 192)
# directions of the reach's shifts, degrees counter-clockwise from +x on screen: every
# 45° from 15°, so no shift is along an axis and every octant is tried
REACH_ANGLES = tuple(range(15, 360, 45))
MEASURED_FILE = Path(__file__).resolve().parents[1] / "src/flowdir/estimators/_measured.py"


def check_targets(summaries: list[evaluate.Summary]) -> list[str]:
    by = {s.method: s for s in summaries}
    lines = []
    for preset, (epe, base, base_readme_ms, target_ms) in TARGETS.items():
        if preset not in by or base not in by:
            continue
        s, b = by[preset], by[base]
        ratio = s.ms / b.ms
        budget = target_ms / base_readme_ms
        equiv = ratio * base_readme_ms
        ok_e = "✓" if s.epe <= epe else "✗"
        ok_t = "✓" if ratio <= budget else "✗"
        lines.append(
            f"{preset:9s} EPE {s.epe:.3f} ≤ {epe:.2f} {ok_e}   time {ratio:.2f}× {base} "
            f"(≤ {budget:.2f}×, ≈ {equiv:,.0f} ms at the README's {base} speed; "
            f"≤ {target_ms:,.0f} ms) {ok_t}"
        )
    return lines


def check_large_targets(summaries: list[evaluate.Summary]) -> list[str]:
    """Each preset against its raw counterpart: mean EPE ratio, and the worst pair."""
    by = {s.method: s for s in summaries}
    lines = []
    for preset, (base, ratio) in LARGE_TARGETS.items():
        if preset not in by or base not in by:
            continue
        s, b = by[preset], by[base]
        ok = "✓" if s.epe <= ratio * b.epe else "✗"
        worst = max(s.per_sequence, key=lambda q: s.per_sequence[q] / max(b.per_sequence[q], 1e-9))
        w = s.per_sequence[worst] / max(b.per_sequence[worst], 1e-9)
        ok_w = "✓" if w <= PAIR_TOLERANCE else "✗"
        lines.append(
            f"{preset:9s} EPE {s.epe:.3f} ≤ {ratio:.1f} × {base} {b.epe:.3f} {ok}   worst pair "
            f"{worst} {w:.2f}× (≤ {PAIR_TOLERANCE:.2f}×) {ok_w}"
        )
    return lines


def reach(method: str, shifts: tuple[int, ...] = REACH_SHIFTS) -> float:
    """Largest whole-frame shift (px) of a 640×480 texture found with mean EPE < 0.5 px
    in every one of :data:`REACH_ANGLES` directions.

    Magnitudes go up one by one; the first one missed in any direction ends the search
    (a reach along one axis only hid diagonal failures: fast found (96, 0) but not
    (88, −35.2) until the stage's seed was checked among several candidates). EPE
    counts the pixels at least 16 px inside the frame whose true match is in frame1
    too (the Fourier shift wraps around; a real shift would not).
    """
    a = evaluate.texture((480, 640), seed=8)
    ys, xs = np.mgrid[0:480, 0:640]
    inner = (xs >= 16) & (xs < 624) & (ys >= 16) & (ys < 464)
    best = 0.0
    for s in shifts:
        for angle in REACH_ANGLES:
            dx, dy = s * np.cos(np.radians(angle)), -s * np.sin(np.radians(angle))
            f = estimators.estimate(a, evaluate.fourier_shift(a, dx, dy), method=method)
            lands = (xs + dx >= 0) & (xs + dx <= 639) & (ys + dy >= 0) & (ys + dy <= 479)
            epe = float(np.hypot(f.dx - dx, f.dy - dy)[inner & lands].mean())
            if epe >= 0.5:
                return best
        best = float(s)
    return best


def _chunks(text: str, width: int) -> list[str]:
    words, lines, line = text.split(" "), [], ""
    for w in words:
        if line and len(line) + len(w) + 1 > width:
            lines.append(line + " ")
            line = w
        else:
            line = f"{line} {w}" if line else w
    return [*lines, line]


def write_measured(
    summaries: list[evaluate.Summary], command: str, reaches: dict[str, float]
) -> None:
    by = {s.method: s for s in summaries}
    base = {n: by[n].ms for n in ("dis-fast", "dis-medium", "deepflow") if n in by}
    note = (
        f"{datetime.date.today().isoformat()}, {platform.machine()} {cv2.getNumberOfCPUs()} cores, "
        f"OpenCV {cv2.__version__}; raw baselines in the same run: "
        + ", ".join(f"{k} {v:.1f} ms" for k, v in base.items())
    )
    rows = "\n".join(
        f"    {json.dumps(s.method)}: ({s.epe:.3f}, {s.ae:.2f}, {s.ms:.1f}),"
        for s in summaries
        if s.method in estimators.method_names()
    )
    MEASURED_FILE.write_text(
        '"""Accuracy and speed of every registered method, as ``flowdir methods`` shows them.\n\n'
        "Written by ``bench/accuracy.py --write-measured``; do not edit by hand.\n"
        '"""\n\n'
        f"MEASURED_COMMAND = {json.dumps(command)}\n"
        "MEASURED_NOTE = (\n"
        + "".join(f"    {json.dumps(part, ensure_ascii=False)}\n" for part in _chunks(note, 80))
        + ")\n\n"
        "#: name -> (mean EPE px, mean AE °, median ms per pair) on the 8 Middlebury pairs\n"
        f"MEASURED: dict[str, tuple[float, float, float]] = {{\n{rows}\n}}\n\n"
        "#: name -> largest whole-frame shift (px) of a 640×480 texture found with\n"
        "#: mean EPE < 0.5 px in all 8 directions tried (bench/accuracy.py's reach)\n"
        "MEASURED_REACH: dict[str, float] = {\n"
        + "".join(f"    {json.dumps(k)}: {v:.0f},\n" for k, v in reaches.items())
        + "}\n",
        encoding="utf-8",
    )
    print(f"wrote {MEASURED_FILE}")


def _progress(r: evaluate.Result) -> None:
    print(f"  {r.sequence:14s} {r.method:14s} {r.epe:.3f} px {r.ms:9.1f} ms", file=sys.stderr)


def _cpu_timed(method: str, cpu: dict[tuple[int, str], list[float]]) -> Any:
    """``estimate`` with ``method``, its process CPU seconds kept per (frame0, method)."""

    def run(a: np.ndarray, b: np.ndarray) -> Any:
        t = time.process_time()
        f = estimators.estimate(a, b, method=method)
        cpu.setdefault((id(a), method), []).append(time.process_time() - t)
        return f

    return run


def _with_cpu_times(
    results: list[evaluate.Result],
    pairs: list[evaluate.Pair],
    cpu: dict[tuple[int, str], list[float]],
) -> list[evaluate.Result]:
    """The results with ``ms`` the median CPU time of the timed runs (the first run of
    each pair and method, the scored warm-up, left out), as the wall times are."""
    frame_of = {p.name: id(p.frame0) for p in pairs}
    out = []
    for r in results:
        runs = cpu[(frame_of[r.sequence], r.method)][1:]
        out.append(dataclasses.replace(r, ms=1000 * statistics.median(runs)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", action="append", default=[], metavar="DIR",
                    help="data set folder (Middlebury, Sintel or KITTI layout); repeatable or "
                    "comma-separated (default: Middlebury, found automatically)")  # fmt: skip
    ap.add_argument("--methods", default="", help="comma-separated names (default: all)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per pair after a warm-up")
    ap.add_argument("--no-synthetic", action="store_true", help="skip the synthetic suite")
    ap.add_argument("--cpu", action="store_true",
                    help="time by the process's CPU time (all threads) instead of the wall "
                    "clock: steadier on a shared machine, where other jobs stretch wall "
                    "time unevenly")  # fmt: skip
    ap.add_argument("--write-measured", action="store_true",
                    help="store the Middlebury numbers and the presets' reach "
                    "for 'flowdir methods'")  # fmt: skip
    args = ap.parse_args()
    names = [n for n in args.methods.split(",") if n] or estimators.method_names()
    for preset, (base, _) in LARGE_TARGETS.items():
        if preset in names and base not in names:
            names.append(base)  # the raw counterpart, measured beside the preset
    for n in names:
        estimators.get_method(n)
    folders = [d for arg in args.data for d in arg.split(",") if d]
    datasets = []
    if not folders:
        root = evaluate.find_middlebury(None)
        if root is None:
            print(
                "Middlebury data not found (../shared/data/middlebury); skipping it.",
                file=sys.stderr,
            )
        else:
            datasets.append(("middlebury", evaluate.load_dataset(root, name="middlebury")))
    for d in folders:
        pairs = evaluate.load_dataset(d)
        middlebury = (Path(d) / pairs[0].name / "flow10.flo").is_file()
        label = "middlebury" if middlebury else pairs[0].dataset
        datasets.append((label, [dataclasses.replace(p, dataset=label) for p in pairs]))
    if not args.no_synthetic:
        datasets.append(("synthetic", evaluate.synthetic_suite()))
    for label, pairs in datasets:
        print(f"running {len(names)} methods on {len(pairs)} {label} pairs …", file=sys.stderr)
        cpu: dict[tuple[int, str], list[float]] = {}
        results = evaluate.benchmark(
            pairs,
            {n: _cpu_timed(n, cpu) for n in names} if args.cpu else names,
            repeat=args.repeat,
            progress=None if args.cpu else _progress,
        )
        if args.cpu:
            results = _with_cpu_times(results, pairs, cpu)
            for r in results:
                _progress(r)
        summaries = evaluate.summarize(results)
        print(f"\n## {label} ({len(pairs)} pairs)\n")
        if args.cpu:
            print("Times: process CPU ms (all threads), not wall clock.\n")
        print(evaluate.markdown_table(summaries))
        print()
        if label == "middlebury":
            for line in check_targets(summaries):
                print(line)
            if args.write_measured:
                reaches = {p: reach(p) for p in estimators.PRESETS}
                for p, r in reaches.items():
                    print(f"{p:9s} reach {r:.0f} px")
                write_measured(
                    summaries, "python bench/accuracy.py " + " ".join(sys.argv[1:]), reaches
                )
        elif label != "synthetic":
            for line in check_large_targets(summaries):
                print(line)
    print(f"\ncommand: python bench/accuracy.py {' '.join(sys.argv[1:])}")


if __name__ == "__main__":
    main()
