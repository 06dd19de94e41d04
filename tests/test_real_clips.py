"""The issue-12 targets on the real annotated clips (``../shared/data/real``), through the CLI.

Every expected number comes from the hand annotations (``<clip>.json``: still
intervals, line crossings), never from what flowdir printed. Spans are cut with
``--start``/``--end`` to keep the module around a minute; ``bench/real_bench.py``
runs the same checks on the whole clips. Skipped, saying so, where the clips are absent.
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(os.environ.get("FLOWDIR_REAL_DATA", ROOT.parent / "shared" / "data" / "real"))

pytestmark = pytest.mark.skipif(
    not (DATA / "car-detection.json").is_file(),
    reason=f"real annotated clips not found at {DATA} (set FLOWDIR_REAL_DATA)",
)


def _run(tmp: Path, clip: str, args: list[str]) -> dict[str, Any]:
    rows, objs, evs = tmp / "rows.csv", tmp / "objects.csv", tmp / "events.csv"
    cmd = [
        sys.executable,
        "-m",
        "flowdir",
        "video",
        str(DATA / f"{clip}.mp4"),
        "--method",
        "fast",
        "--json",
        "--quiet",
        "--out",
        str(rows),
        "--objects",
        str(objs),
        "--events",
        str(evs),
        *args,
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=240)
    assert p.returncode == 0, p.stderr[-2000:]
    read = lambda f: list(csv.DictReader(f.open())) if f.exists() else []  # noqa: E731
    return {
        "summary": json.loads(p.stdout),
        "rows": [r for r in read(rows) if r["scope"] == "frame"],
        "objects": read(objs),
        "events": read(evs),
        "ann": json.loads((DATA / f"{clip}.json").read_text()),
    }


@pytest.fixture(scope="module")
def car(tmp_path_factory) -> dict[str, Any]:
    """Car park 9.5–19.5 s: the still interval 9.2–14.24 s, then cars 2 (down) and 3
    (up) passing each other across L1."""
    tmp = tmp_path_factory.mktemp("car")
    r = _run(
        tmp,
        "car-detection",
        ["--start", "9.5", "--end", "19.5", "--expect", "90±45", "--line", "L1=0,216,767,216"],
    )
    r["span"] = (9.5, 19.5)
    return r


@pytest.fixture(scope="module", params=[(0.0, 8.0), (19.5, 26.0)], ids=["0-8s", "19.5-26s"])
def people(request, tmp_path_factory) -> dict[str, Any]:
    """One-by-one in two slices of the first 30 s: 0–8 s (still 0–5.7 s, person 1 walks
    in across A at 6.6 s) and 19.5–26 s (still 20.5–22.5 s, person 2 across A at 23.1 s)."""
    t0, t1 = request.param
    tmp = tmp_path_factory.mktemp("people")
    span = ["--end", str(t1)] if t0 == 0 else ["--start", str(t0), "--end", str(t1)]
    r = _run(
        tmp, "one-by-one-person-detection", [*span, "--expect", "0±45", "--line", "A=0,300,560,300"]
    )
    r["span"] = (t0, t1)
    return r


def _heading(p1, p2, direction: str) -> float:
    """Annotation ``a->b`` (left → right of P1→P2 on screen) as a right-ccw heading."""
    h = math.degrees(math.atan2(-(p2[0] - p1[0]), -(p2[1] - p1[1])))
    return h if direction == "a->b" else (h + 360.0) % 360.0 - 180.0


def _angdiff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _expected_counts(r: dict[str, Any], line: str) -> dict[float, int]:
    (ln,) = [x for x in r["ann"]["lines"] if x["name"].split()[0] == line]
    t0, t1 = r["span"]
    out = {_heading(ln["p1"], ln["p2"], d): 0 for d in ("a->b", "b->a")}
    for c in ln["crossings"]:
        if t0 <= c["t_cross_s"] < t1:
            out[_heading(ln["p1"], ln["p2"], c["direction"])] += 1
    return out


def _got_counts(r: dict[str, Any], line: str, heading: float) -> int:
    (ln,) = [x for x in r["summary"]["lines"] if x["name"] == line]
    return sum(int(c["count"]) for c in ln["crossings"] if _angdiff(c["heading_deg"], heading) < 1)


def _still(r: dict[str, Any]) -> tuple[list[tuple[float, float]], list[dict[str, Any]]]:
    """The annotated still intervals inside the span as pair-time ranges, and the pairs
    inside one (uncertain bins left out).

    An interval [a, b) runs from its first still frame to the first frame where motion
    resumes: its still pairs start at a or later and end by b − 1 frame. The annotation
    gives first and last visible frames ±1 frame, so one frame comes off each edge of
    that range: pairs from a + 1 frame to b − 2 frames."""
    f = 1.0 / float(r["ann"]["decode"]["fps"])
    t0, t1 = r["span"]
    ivals = []
    for a, b in r["ann"]["still_intervals"]["frame_accurate"]:
        a, b = max(a + f, t0), min(b - 2 * f, t1)
        if b - a >= f - 1e-9:
            ivals.append((a, b))
    unc = [(b["t0"], b["t1"]) for b in r["ann"]["bins"] if b.get("state") == "uncertain"]
    pairs = []
    for x in r["rows"]:
        t, t2 = float(x["t"]), float(x["t"]) + float(x["dt"])
        inside = any(a - 1e-6 <= t and t2 <= b + 1e-6 for a, b in ivals)
        if inside and not any(t < u1 and t2 > u0 for u0, u1 in unc):
            pairs.append(x)
    return ivals, pairs


def _assert_still(r: dict[str, Any]) -> None:
    ivals, pairs = _still(r)
    assert ivals and len(pairs) >= 10, "the span holds an annotated still interval"
    moving = [float(x["t"]) for x in pairs if x["direction_deg"] != ""]
    assert len(moving) <= 0.02 * len(pairs), f"pairs with a direction in still intervals: {moving}"
    frames = {int(x["frame"]) for x in pairs}
    rows = [(o["t"], o["id"]) for o in r["objects"] if int(o["frame"]) in frames]
    assert not rows, f"object rows (t, id) in still intervals: {rows}"
    ends = {int(t["id"]): t["t_end"] for t in r["summary"].get("tracks", [])}
    bad = []
    for e in r["events"]:
        s = float(e["start"])
        tid = e.get("track_id") or ""
        end = float(e["end"]) if e["end"] else (ends.get(int(tid), math.inf) if tid else math.inf)
        if any(s < b and end > a for a, b in ivals):
            bad.append((e["scope"], tid, e["start"], e["end"]))
    assert not bad, f"alerts overlapping still intervals (scope, track, start, end): {bad}"


def test_car_park_line_counts(car):
    want = _expected_counts(car, "L1")
    assert want == {-90.0: 1, 90.0: 1}  # cars 2 (down) and 3 (up), from the annotation
    for h, n in want.items():
        got = _got_counts(car, "L1", h)
        assert abs(got - n) <= 0.2 * n, f"L1 heading {h:+.0f}°: {got} crossings, annotated {n}"


def test_car_park_still_interval(car):
    _assert_still(car)


def test_people_still_intervals(people):
    _assert_still(people)


def test_people_line_a(people):
    want = _expected_counts(people, "A")
    assert want == {-90.0: 0, 90.0: 1}  # person 1 or 2 walks in (up the screen)
    for h, n in want.items():
        got = _got_counts(people, "A", h)
        ok = got == 0 if n == 0 else abs(got - n) <= 0.2 * n
        assert ok, f"line A heading {h:+.0f}°: {got} crossings, annotated {n}"
