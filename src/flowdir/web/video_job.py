"""The video job: :func:`flowdir.analyze_video` on an upload, with what the page shows.

Besides the library's summary, rows and events, a job adds to the summary a
summary per region (``regions``), the series the page's chart plots
(``timeline``) and which pair its pictures show (``pictures``: the most active
one); with ``annotate`` it writes ``annotated.mp4``. With objects on (the default)
it writes ``objects.csv`` (one row per track per pair) and the summary's ``tracks``
gain the lines each crossed (``crossed``) and their path (``path``: centroids and
the last box, source pixels); with counting lines it writes ``counts.csv`` (per line,
heading and time bin) and the summary's ``lines`` hold the counts per heading.

``timeline.png`` (direction and speed over time) and the pictures of that pair
(``color.png``, ``arrows.png``, ``rose.png``) are drawn when first asked for
(:func:`render_file`): the job is done as soon as its numbers are, and a client
that only wants numbers never waits for pictures (about 0.3 s and 0.7 s at
640×480 on the 2-core development machine).
"""

from __future__ import annotations

import csv
import math
import os
import threading
from pathlib import Path
from typing import Any

from .. import motion
from ..video.options import AnalysisOptions
from ..viz import pair_pictures
from .jobs import Job, JobResult, ProgressFn
from .options import check_video_options, video_plan
from .pairs import analyse_pair, timeline_png

__all__ = ["analyze_video_runner", "chart_series", "deferred_files", "expected_pairs",
           "render_file"]  # fmt: skip

PICTURE_FILES = ("color.png", "arrows.png", "rose.png")
OBJECTS_FILE = "objects.csv"
COUNTS_FILE = "counts.csv"
TIMELINE_FILE = "timeline.png"
_RENDER = threading.Lock()  # one drawing at a time; the second asker finds it done


def expected_pairs(info: Any, *, start: float | None, end: float | None, step: int,
                   max_frames: int | None) -> int | None:  # fmt: skip
    """About how many pairs a run over ``info``'s source will give (None: unknown)."""
    frames = info.frames
    if frames is None and info.duration and info.fps:
        frames = round(info.duration * info.fps)
    if frames is None:
        return None
    if info.fps and (start or end):
        t1 = info.duration if end is None or info.duration is None else min(end, info.duration)
        if t1 is not None:
            frames = min(frames, round((t1 - (start or 0.0)) * info.fps) + 1)
    kept = (max(frames, 1) - 1) // step + 1
    if max_frames is not None:
        kept = min(kept, max_frames)
    return max(kept - 1, 1)


def chart_series(rows: list[dict[str, Any]], scope: str, reference: str) -> dict[str, Any]:
    """One scope's rows as the page's chart plots them.

    Directions are shown in a 360° window centred (to 45°) on the scope's mean
    direction, so a steady direction near ±180° does not split across the edges
    (as :func:`flowdir.viz.timeline` draws it); the smoothed line is broken where it
    wraps.
    """
    from .. import circular

    rs = [r for r in rows if r.get("scope") == scope]
    d = [math.nan if r["direction_deg"] is None else r["direction_deg"] for r in rs]
    mean = circular.mean_angle(d, reference=reference).direction if rs else math.nan
    center = 0.0 if not math.isfinite(mean) else 45.0 * round(mean / 45.0)

    def recentre(values: list[float]) -> list[float | None]:
        out = []
        for v in values:
            ok = v is not None and math.isfinite(v)
            out.append(center + float(motion.angle_difference(v, center)) if ok else None)
        return out

    direction = recentre(d)
    smoothed = recentre([r.get("direction_smoothed_deg") for r in rs])
    for i in range(1, len(smoothed)):
        a, b = smoothed[i - 1], smoothed[i]
        if a is not None and b is not None and abs(b - a) > 180:
            smoothed[i - 1] = None  # no line across the window
    ticks = [center + 90.0 * k for k in range(-2, 3)]
    return {
        "scope": scope,
        "center_deg": center,
        "ticks_deg": ticks,
        # what each tick is in the job's angle range (225 in a window around 180 is −135)
        "tick_labels": [f"{float(motion.angle_difference(v, 0.0)):.0f}°" for v in ticks],
        "t": [r["t"] for r in rs],
        "direction_deg": direction,
        "smoothed_deg": smoothed if any(v is not None for v in smoothed) else None,
        "speed": [r["speed"] for r in rs],
        "alert": [bool(r.get("alert")) for r in rs],
    }


def _most_active(rows: list[dict[str, Any]], scope: str) -> dict[str, Any] | None:
    """The pair of ``scope`` where the largest share of pixels moves (the first such)."""
    moving = [r for r in rows if r.get("scope") == scope and r["direction_deg"] is not None]
    return max(moving, key=lambda r: r["moving_fraction"], default=None)


def analyze_video_runner(
    path: Path,
    *,
    progress: ProgressFn,
    cancel: threading.Event,
    outdir: Path,
    filename: str = "",
    **options: Any,
) -> JobResult:
    """Run :func:`flowdir.analyze_video` on ``path`` with the job's JSON ``options``."""
    from .. import video

    o, annotate = video_plan(options)
    name = filename or path.name
    window = {k: getattr(o, k) for k in ("start", "end", "step", "scale", "max_frames")}
    info = video.open_source(path, **window).info  # a file that is no video fails here
    expected = expected_pairs(info, start=o.start, end=o.end, step=o.step, max_frames=o.max_frames)

    def on_pair(done: int, _total: int | None) -> None:
        if expected:
            progress(min(done / expected, 0.99), f"pair {done} of ~{expected}")
        else:
            progress(0.0, f"pair {done}")

    progress(0.0, "starting")
    outdir.mkdir(parents=True, exist_ok=True)
    objects_csv = outdir / OBJECTS_FILE if o.objects else None
    counts_csv = outdir / COUNTS_FILE if o.lines else None
    result = video.analyze_video(
        path,
        o,
        annotate=outdir / "annotated.mp4" if annotate else None,
        objects_out=objects_csv,
        counts_out=counts_csv,
        progress=on_pair,
        cancel=cancel,
    )
    if cancel.is_set():
        return JobResult(result.summary, result.rows, result.events)
    rows, events = result.rows, result.events
    reference = o.reference
    summary = dict(result.summary, source=name)
    scopes = list(dict.fromkeys(r["scope"] for r in rows))
    regions = {}
    for scope in scopes[1:]:
        rs = [r for r in rows if r["scope"] == scope]
        regions[scope] = video.summarize(
            [r["t"] for r in rs],
            [r["dt"] for r in rs],
            [math.nan if r["direction_deg"] is None else r["direction_deg"] for r in rs],
            [r["speed"] for r in rs],
            reference=reference,
            speed_unit=summary["speed_unit"],
            events=[e for e in events if e["scope"] == scope],
        )
    summary["regions"] = regions
    if objects_csv is not None and objects_csv.is_file():
        summary["tracks"] = _tracks_with_paths(summary.get("tracks") or [], objects_csv)
    summary["timeline"] = {s: chart_series(rows, s, reference) for s in scopes}
    if rows:
        focus = scopes[1] if len(scopes) > 1 and o.regions else "frame"
        row = _most_active(rows, focus) or rows[0]
        summary["pictures"] = {
            k: row[k] for k in ("pair", "t", "dt", "scope", "direction_deg", "speed", "speed_unit")
        }
    return JobResult(summary, rows, events)


#: Longest path per track in the summary (its centroids, evenly thinned).
PATH_POINTS = 60


def _tracks_with_paths(tracks: list[dict[str, Any]], objects_csv: Path) -> list[dict[str, Any]]:
    """The summary's tracks, each with ``crossed`` (the lines it was counted on, in
    order), ``path`` ([[cx, cy], …], source pixels) and ``box`` (its last [x, y, w, h])."""
    paths: dict[int, list[list[float]]] = {}
    boxes: dict[int, list[float]] = {}
    crossed: dict[int, list[str]] = {}
    with objects_csv.open(newline="", encoding="utf-8") as f:
        for r in csv.DictReader(f):
            try:
                tid = int(r["id"])
                paths.setdefault(tid, []).append([float(r["cx"]), float(r["cy"])])
                boxes[tid] = [float(r[k]) for k in ("x", "y", "w", "h")]
            except (KeyError, ValueError):
                continue
            for name in filter(None, (r.get("crossed") or "").split(";")):
                if name not in crossed.setdefault(tid, []):
                    crossed[tid].append(name)
    out = []
    for tr in tracks:
        tid = tr.get("id")
        pts = paths.get(tid, [])
        if len(pts) > PATH_POINTS:
            idx = [round(i * (len(pts) - 1) / (PATH_POINTS - 1)) for i in range(PATH_POINTS)]
            pts = [pts[i] for i in idx]
        out.append({**tr, "crossed": crossed.get(tid, []), "path": pts, "box": boxes.get(tid)})
    return out


def deferred_files(result: JobResult) -> tuple[str, ...]:
    """The files :func:`render_file` can draw for a finished job."""
    if not result.rows:
        return ()
    return (TIMELINE_FILE, *PICTURE_FILES) if result.summary.get("pictures") else (TIMELINE_FILE,)


def render_file(name: str, *, job: Job, result: JobResult, upload: Path, outdir: Path) -> None:
    """Draw ``name`` (one of :func:`deferred_files`) into ``outdir`` unless it is there."""
    with _RENDER:
        if (outdir / name).is_file():
            return
        outdir.mkdir(parents=True, exist_ok=True)
        if name == TIMELINE_FILE:
            part = outdir / f".{name}.part.png"
            timeline_png(result.rows, result.events, part, title=job.filename)
            os.replace(part, outdir / name)
        elif name in PICTURE_FILES:
            pngs = _pictures(upload, result.summary["pictures"], video_plan(job.options).options)
            for key, data in pngs.items():
                part = outdir / f".{key}.png.part"
                part.write_bytes(data)
                os.replace(part, outdir / f"{key}.png")
        else:
            raise KeyError(name)


def _pictures(path: Path, pair: dict[str, Any], o: AnalysisOptions) -> dict[str, bytes]:
    """The pictures (PNG bytes) of the pair that starts at ``pair["t"]``."""
    from .. import video

    src = video.open_source(
        path, start=pair["t"], step=o.step, scale=o.scale, max_frames=2, color=True
    )
    frames = list(src)
    if len(frames) < 2:
        raise FileNotFoundError(f"the video no longer has the frames at t={pair['t']} s")
    f0, f1 = frames
    region = o.regions[0] if pair["scope"] != "frame" and o.regions else None
    _answer, flow, stats, hist = analyse_pair(
        f0.gray,
        f1.gray,
        method=o.method,
        dt=f1.t - f0.t,
        reference=o.reference,
        region=region,
        camera=o.camera,
        noise_floor=o.noise_floor,
        consistency=False,
        params=o.params,
    )
    return pair_pictures(f0.color, flow, stats, hist, o.reference)


analyze_video_runner.check_options = check_video_options  # type: ignore[attr-defined]
analyze_video_runner.deferred_files = deferred_files  # type: ignore[attr-defined]
analyze_video_runner.render_file = render_file  # type: ignore[attr-defined]
