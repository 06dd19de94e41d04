"""Accuracy and speed of every flowdir method on Middlebury and the synthetic suite.

Prints one Markdown table per dataset (mean EPE px, mean AE °, direction error °,
median ms per pair, time as a multiple of raw DIS fast) and checks the presets'
targets. Times are judged as ratios to the raw OpenCV baselines measured in the
same run, scaled by the data README's figures (DIS fast 7.6 ms, DIS medium 31 ms,
DeepFlow 865 ms), because the machine is shared.

    python bench/accuracy.py                      # everything, 3 timed runs per pair
    python bench/accuracy.py --methods fast,balanced,accurate,dis-fast,dis-medium,deepflow
    python bench/accuracy.py --repeat 5 --write-measured   # refresh 'flowdir methods'
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
from pathlib import Path

import cv2

from flowdir import estimators, evaluate

TARGETS = {
    # preset: (EPE px, baseline, README ms of the baseline, target ms)
    "fast": (0.60, "dis-fast", 7.6, 10.0),
    "balanced": (0.40, "dis-medium", 31.0, 60.0),
    "accurate": (0.25, "deepflow", 865.0, 2000.0),
}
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


def _chunks(text: str, width: int) -> list[str]:
    words, lines, line = text.split(" "), [], ""
    for w in words:
        if line and len(line) + len(w) + 1 > width:
            lines.append(line + " ")
            line = w
        else:
            line = f"{line} {w}" if line else w
    return [*lines, line]


def write_measured(summaries: list[evaluate.Summary], command: str) -> None:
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
        f"MEASURED: dict[str, tuple[float, float, float]] = {{\n{rows}\n}}\n",
        encoding="utf-8",
    )
    print(f"wrote {MEASURED_FILE}")


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", help="Middlebury-layout folder (default: found automatically)")
    ap.add_argument("--methods", default="", help="comma-separated names (default: all)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per pair after a warm-up")
    ap.add_argument("--no-synthetic", action="store_true", help="skip the synthetic suite")
    ap.add_argument("--write-measured", action="store_true",
                    help="store the Middlebury numbers for 'flowdir methods'")  # fmt: skip
    args = ap.parse_args()
    names = [n for n in args.methods.split(",") if n] or estimators.method_names()
    for n in names:
        estimators.get_method(n)
    root = evaluate.find_middlebury(args.data)
    datasets = []
    if root is None:
        print(
            "Middlebury data not found (../shared/data/middlebury); skipping it.", file=sys.stderr
        )
    else:
        datasets.append(("middlebury", evaluate.load_middlebury(root)))
    if not args.no_synthetic:
        datasets.append(("synthetic", evaluate.synthetic_suite()))
    for label, pairs in datasets:
        print(f"running {len(names)} methods on {len(pairs)} {label} pairs …", file=sys.stderr)
        results = evaluate.benchmark(
            pairs,
            names,
            repeat=args.repeat,
            progress=lambda r: print(
                f"  {r.sequence:14s} {r.method:14s} {r.epe:.3f} px {r.ms:9.1f} ms", file=sys.stderr
            ),
        )
        summaries = evaluate.summarize(results)
        print(f"\n## {label} ({len(pairs)} pairs)\n")
        print(evaluate.markdown_table(summaries))
        if label == "middlebury":
            print()
            for line in check_targets(summaries):
                print(line)
            if args.write_measured:
                write_measured(summaries, "python bench/accuracy.py " + " ".join(sys.argv[1:]))
    print(f"\ncommand: python bench/accuracy.py {' '.join(sys.argv[1:])}")


if __name__ == "__main__":
    main()
