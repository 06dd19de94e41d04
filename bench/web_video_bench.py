"""Video job throughput: POST /api/v1/jobs → done, against `flowdir video` on the same clip.

Makes a clip with scripts/make_sample_clip.py (a textured disc over a still
background, at ``--size`` for ``--seconds``), then, alternating, ``--repeat`` times:

* **CLI** — ``flowdir video CLIP --method M --json --quiet`` in a subprocess; wall time
  from start to exit (Python start-up and imports included, as a user waits for them);
* **job** — ``flowdir serve`` (started once, before the clock) on loopback: upload the
  clip with ``POST /api/v1/jobs`` (``{"method": M}``), poll ``GET /api/v1/jobs/{id}``
  every 50 ms until it is done; wall time from the upload's first byte to "succeeded".
  A job does more than the CLI: it keeps every row (stored as JSON in SQLite) and the
  series of the page's chart. The pictures of one pair and the timeline PNG are drawn
  when first asked for; their times are printed apart.

Both report ``fps_processed`` too: pairs per second inside ``analyze_video``'s loop,
without start-up or the job's extras. Prints a table; the target is job ≥ 0.9 × CLI
pairs/s end to end. Compare rows of one run only (the machine is shared and noisy).

    .venv/bin/python bench/web_video_bench.py
    .venv/bin/python bench/web_video_bench.py --size 320x240 --seconds 8 --method balanced
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
from web_load import start_server  # bench/ is on the path when run as a script

ROOT = Path(__file__).resolve().parents[1]


def make_clip(path: Path, size: tuple[int, int], seconds: float) -> dict:
    spec = importlib.util.spec_from_file_location(
        "make_sample_clip", ROOT / "scripts" / "make_sample_clip.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.write(path, size=size, seconds=seconds)


def run_cli(clip: Path, method: str) -> dict:
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-m", "flowdir", "video", str(clip), "--method", method, "--json",
         "--quiet"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    s = json.loads(out.stdout)
    return {"wall": wall, "pairs": s["pairs"], "loop_fps": s["fps_processed"]}


def run_job(http: httpx.Client, clip: Path, method: str) -> dict:
    data = clip.read_bytes()
    t0 = time.perf_counter()
    r = http.post(
        "/api/v1/jobs",
        files={"file": (clip.name, data, "video/mp4")},
        data={"options": json.dumps({"method": method})},
    )
    r.raise_for_status()
    job_id = r.json()["id"]
    while True:
        job = http.get(f"/api/v1/jobs/{job_id}").json()
        if job["done"]:
            break
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    if job["state"] != "succeeded":
        raise SystemExit(f"the job {job['state']}: {job['error']}")
    s = http.get(f"/api/v1/jobs/{job_id}/results").json()["summary"]
    drawn = {}
    for name in ("color.png", "timeline.png"):  # drawn on first request (color: all 3 pictures)
        t1 = time.perf_counter()
        http.get(f"/api/v1/jobs/{job_id}/files/{name}").raise_for_status()
        drawn[name] = time.perf_counter() - t1
    http.delete(f"/api/v1/jobs/{job_id}")
    return {"wall": wall, "pairs": s["pairs"], "loop_fps": s["fps_processed"], "drawn": drawn}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--size", default="640x480", help="WIDTHxHEIGHT of the clip")
    ap.add_argument("--seconds", type=float, default=12.0, help="length of the clip (25 fps)")
    ap.add_argument("--method", default="fast")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.lower().split("x"))

    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; "
          f"python {sys.version.split()[0]}")  # fmt: skip
    tmp = Path(tempfile.mkdtemp(prefix="flowdir-bench-"))
    clip = tmp / "clip.mp4"
    truth = make_clip(clip, (w, h), args.seconds)
    print(f"clip: {w}×{h} px, {truth['frames']} frames at {truth['fps']} fps "
          f"({clip.stat().st_size / 1024:.0f} KiB); method {args.method}")  # fmt: skip
    proc, url = start_server([], str(tmp / "data"))
    runs: dict[str, list[dict]] = {"CLI (flowdir video)": [], "job (POST /api/v1/jobs → done)": []}
    try:
        with httpx.Client(base_url=url, timeout=600) as http:
            run_job(http, clip, args.method)  # warm-up: the server's first job imports things
            for _ in range(args.repeat):
                runs["CLI (flowdir video)"].append(run_cli(clip, args.method))
                runs["job (POST /api/v1/jobs → done)"].append(run_job(http, clip, args.method))
    finally:
        proc.terminate()
        proc.wait(10)

    head = (
        f"{'how':<34} {'pairs':>6} {'best s':>7} {'median s':>9} {'pairs/s':>8} "
        f"{'loop pairs/s':>13}"
    )
    print("\n" + head)
    print("-" * len(head))
    best = {}
    for name, rs in runs.items():
        walls = sorted(r["wall"] for r in rs)
        pairs = rs[0]["pairs"]
        loop = max(r["loop_fps"] for r in rs)
        best[name] = (pairs / walls[0], loop)
        print(f"{name:<34} {pairs:>6} {walls[0]:>7.2f} {walls[len(walls) // 2]:>9.2f} "
              f"{pairs / walls[0]:>8.1f} {loop:>13.1f}")  # fmt: skip
    drawn = runs["job (POST /api/v1/jobs → done)"]
    for name in ("color.png", "timeline.png"):
        times = sorted(r["drawn"][name] for r in drawn)
        what = "the 3 pictures of a pair" if name == "color.png" else "the timeline PNG"
        print(f"  then, on first request: {what}, median {times[len(times) // 2]:.2f} s")
    (cli, cli_loop), (job, job_loop) = best.values()
    verdict = "met" if job >= 0.9 * cli else "MISSED"
    print(f"\njob / CLI, end to end (best runs): {job / cli:.2f} (target ≥ 0.9: {verdict})")
    print(f"job / CLI, inside the analysis loop: {job_loop / cli_loop:.2f}")


if __name__ == "__main__":
    main()
