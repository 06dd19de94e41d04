"""The streaming pipeline: frames in, one result per pair out.

:func:`track` turns consecutive frames into one :class:`~flowdir.video.PairResult`
per pair, holding a bounded number of frames in memory whatever the length of the
input (decoding in a thread ahead, ``workers`` pairs in flight at once).
:func:`analyze_video` runs it over a whole source and writes the rows, events,
annotated video and timeline; :func:`replay` recomputes smoothing and alerts from
stored rows, so pieces of one video analysed apart stitch into one pass.
"""

from __future__ import annotations

import collections
import math
import os
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import cv2

from .._results import RowWriter, write_rows
from ..field import FlowField, FlowStats, Region, grid_regions
from ..motion import FlowdirError
from .annotate import AnnotatedWriter
from .results import (
    EVENT_COLUMNS,
    ROW_COLUMNS,
    PairResult,
    VideoResult,
    _num,
    _series_rows,
    summarize,
)
from .sources import Frame, StreamProblem, _Prefetch, _Source, open_source
from .temporal import AlertTracker, Expectation, Temporal, _expectations

__all__ = ["STATS_SAMPLES", "ProgressFn", "analyze_video", "replay", "track"]

#: Statistics are taken on a regular subsample of about this many pixels (the flow
#: itself stays full size): medians and circular means of 25 000 samples are as
#: good as of millions, at a fraction of the time.
STATS_SAMPLES = 25_000


ProgressFn = Callable[[int, int | None], None]


def _scope_values(s: FlowStats) -> tuple[float, float, float, float | None, float | None]:
    o = s.objects
    return (
        s.dominant_direction,
        s.speed_median,
        s.moving_fraction,
        None if o is None else o.dominant_direction,
        None if o is None else o.speed_median,
    )


def replay(
    rows: Sequence[dict[str, Any]],
    *,
    expect: Expectation | dict[str, Expectation] | None = None,
    smooth: int = 5,
    reference: str = "right-ccw",
    compensate: bool = False,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Recompute ``direction_smoothed_deg``, ``alert`` and the events from stored rows.

    ``rows`` are one video's rows in time order (as :meth:`PairResult.rows` gives
    them); the result is new rows and the events, as one :func:`analyze_video`
    pass would have given them.
    """
    out = [dict(r) for r in rows]
    scopes = list(dict.fromkeys(r["scope"] for r in out))
    temporal = Temporal(
        _expectations(expect, scopes), smooth=smooth, reference=reference, compensate=compensate
    )

    def nan(v: Any) -> float:
        return math.nan if v is None else float(v)

    i = 0
    while i < len(out):
        j = i
        while j < len(out) and out[j]["pair"] == out[i]["pair"] and out[j]["t"] == out[i]["t"]:
            j += 1
        group = out[i:j]
        values = {
            r["scope"]: (
                nan(r["direction_deg"]),
                float(r["speed"]),
                float(r["moving_fraction"]),
                None
                if r.get("object_direction_deg") is None and r.get("object_speed") is None
                else nan(r["object_direction_deg"]),
                None if r.get("object_speed") is None else float(r["object_speed"]),
            )
            for r in group
        }
        smoothed, alerts = temporal.update(float(group[0]["t"]), values)
        for r in group:
            if r["scope"] == "frame":
                r["direction_smoothed_deg"] = _num(smoothed)
            r["alert"] = bool(alerts.get(r["scope"], False))
        i = j
    return out, [e.to_dict() for e in temporal.events()]


def track(
    source: str | int | Path | _Source,
    *,
    method: str = "fast",
    reference: str = "right-ccw",
    regions: Sequence[Region] = (),
    grid: tuple[int, int] | None = None,
    expect: Expectation | dict[str, Expectation] | None = None,
    camera: str | None = "affine",
    noise_floor: float | None = None,
    compensate: bool = False,
    smooth: int = 5,
    stats_step: int | None = None,
    workers: int | None = None,
    keep_flow: bool = False,
    fps: float | None = None,
    start: float | None = None,
    end: float | None = None,
    step: int = 1,
    scale: float | None = None,
    max_frames: int | None = None,
    color: bool = False,
    problems: list[StreamProblem] | None = None,
    alert_trackers: dict[str, AlertTracker] | None = None,
    **params: Any,
) -> Iterator[PairResult]:
    """Direction and speed for each pair of consecutive frames of a video, streaming.

    Parameters
    ----------
    source : str, int, Path or an opened source
        See :func:`open_source`.
    method : str
        Flow method or preset (see ``flowdir methods``); ``params`` go to it.
    reference : str
        Reference for every direction (see :mod:`flowdir.motion`).
    regions : sequence of Region
        Also give statistics per region (pixel coordinates of the decoded frames).
    grid : (rows, cols), optional
        Also give statistics per grid cell (scopes ``r0c0`` …).
    expect : Expectation or {scope: Expectation}, optional
        Expected direction: one for the whole frame (scope ``"frame"``) and every
        region, or one per scope.
    camera : {"affine", "homography"} or None
        Fit the global (camera) motion and report object motion apart from it.
    compensate : bool
        Judge the expected direction on the object motion (camera motion removed)
        instead of the raw motion: for a moving camera. With a still camera and
        motion filling the frame (a river), leave it off: the fit would take the
        motion for a camera pan.
    noise_floor : float, optional
        Still below this displacement (px); default chosen per pair from the flow.
    smooth : int
        Pairs in the causal circular moving mean of the direction (1 = off).
    stats_step : int, optional
        Statistics use every ``stats_step``-th pixel in each direction (default:
        about ``STATS_SAMPLES`` samples); the flow itself is computed in full.
    workers : int, optional
        Pairs computed at once (default: one per core).
    keep_flow : bool
        Attach each pair's FlowField and frames to its result (annotated video).
    fps, start, end, step, scale, max_frames, color
        See :func:`open_source`.
    problems : list, optional
        Receives a :class:`StreamProblem` if the source breaks off mid-stream; the
        results up to there have been yielded. Without it the problem is raised.
    alert_trackers : dict, optional
        Receives the :class:`AlertTracker` of each scope, to read events after.

    Yields
    ------
    PairResult
    """
    from ..estimators import estimate

    src = (
        source
        if isinstance(source, _Source)
        else open_source(
            source,
            fps=fps,
            start=start,
            end=end,
            step=step,
            scale=scale,
            max_frames=max_frames,
            color=color or keep_flow,
        )
    )
    shape = (src.info.height, src.info.width)
    regs = list(regions) + (grid_regions(shape, *grid) if grid else [])
    names = [r.name or r.label for r in regs]
    if len(set(names)) != len(names) or "frame" in names:
        raise FlowdirError(
            "regions need distinct names, and 'frame' is reserved for the whole frame"
        )
    if stats_step is None:
        stats_step = max(1, math.ceil(math.sqrt(shape[0] * shape[1] / STATS_SAMPLES)))
    for r in regs:
        r.mask(shape)  # a region outside the frame is an error now, not at the first pair
    named = dict(zip(names, regs, strict=True))
    temporal = Temporal(
        _expectations(expect, ["frame", *names]),
        smooth=smooth,
        reference=reference,
        compensate=compensate,
    )
    if alert_trackers is not None:
        alert_trackers.update(temporal.trackers)

    def analyse(flow: FlowField) -> tuple[FlowStats, dict[str, FlowStats]]:
        stats = flow.statistics(
            reference=reference, noise_floor=noise_floor, camera=camera, sample=stats_step
        )
        per_region = {
            n: flow.statistics(
                reference=reference, noise_floor=stats.noise_floor, region=r, sample=stats_step
            )
            for n, r in named.items()
        }
        return stats, per_region

    def finish(job: tuple[Any, ...]) -> PairResult:
        index, prev, cur, fut = job
        flow, (stats, per_region) = fut.result()
        values = {"frame": _scope_values(stats)}
        values.update((n, _scope_values(st)) for n, st in per_region.items())
        smoothed, alerts = temporal.update(prev.t, values)
        return PairResult(
            index,
            prev.t,
            cur.t - prev.t,
            prev.index,
            stats,
            per_region,
            smoothed,
            alerts,
            flow if keep_flow else None,
            (prev, cur) if keep_flow else None,
        )

    # Decoding runs in a thread a few frames ahead; `workers` pairs are in flight at
    # once, each computing its flow and statistics in a pool thread (OpenCV and numpy
    # release the GIL). OpenCV's own threads split one small DIS problem poorly, so
    # whole pairs side by side use the cores better; results are taken in order.
    n_workers = max(1, int(workers if workers is not None else (os.cpu_count() or 1)))

    def solve(prev: Frame, cur: Frame) -> tuple[FlowField, tuple[FlowStats, dict]]:
        flow = estimate(prev.gray, cur.gray, method=method, dt=cur.t - prev.t, **params)
        return flow, analyse(flow)

    frames = _Prefetch(src)
    pool = ThreadPoolExecutor(n_workers, thread_name_prefix="flowdir-pair")
    cv_threads = cv2.getNumThreads()
    if n_workers > 1:
        cv2.setNumThreads(1)  # restored below; whole pairs side by side use the cores
    in_flight: collections.deque[tuple[int, Frame, Frame, Any]] = collections.deque()
    pair = 0
    try:
        it = iter(frames)
        prev = next(it, None)
        if prev is None:
            raise FlowdirError(f"{src.info.name}: no frames in the chosen range")
        for cur in it:
            if not cur.t > prev.t:  # a repeated timestamp adds no time: skip the frame
                continue
            in_flight.append((pair, prev, cur, pool.submit(solve, prev, cur)))
            if len(in_flight) > n_workers:
                yield finish(in_flight.popleft())
            pair += 1
            prev = cur
        while in_flight:
            yield finish(in_flight.popleft())
    except StreamProblem as exc:
        while in_flight:
            yield finish(in_flight.popleft())
        if problems is None:
            raise
        problems.append(exc)
    finally:
        frames.close()
        pool.shutdown(wait=True, cancel_futures=True)
        cv2.setNumThreads(cv_threads)


def analyze_video(
    source: str | int | Path,
    *,
    out: str | Path | None = None,
    events: str | Path | None = None,
    annotate: str | Path | None = None,
    plot: str | Path | None = None,
    m_per_px: float | None = None,
    keep_rows: bool = True,
    progress: ProgressFn | None = None,
    cancel: threading.Event | None = None,
    **options: Any,
) -> VideoResult:
    """Analyse a whole video: per-pair rows, alerts, a summary, files.

    Parameters
    ----------
    source : str, int or Path
        See :func:`open_source`.
    out : path, optional
        Per-pair rows as ``.csv``, ``.jsonl`` or ``.parquet`` (written as they come).
    events : path, optional
        Alerts as ``.csv``, ``.jsonl`` or ``.parquet``.
    annotate : path, optional
        A video (``.mp4``) with arrows and a compass drawn on every pair's first frame.
    plot : path, optional
        A PNG timeline of direction and speed with alerts shaded.
    m_per_px : float, optional
        Metres per pixel: adds m/s and km/h to the rows.
    keep_rows : bool
        Keep every row in memory for ``VideoResult.rows`` (off for very long inputs
        when only files are wanted; memory then stays bounded).
    progress : callable, optional
        ``progress(pairs_done, pairs_expected_or_None)`` after each pair.
    cancel : threading.Event, optional
        Set it to stop early; what was computed is kept (``summary["stopped"]``).
    **options
        Passed to :func:`track` (method, reference, regions, grid, expect, camera,
        noise_floor, smooth, fps, start, end, step, scale, max_frames, params).

    Returns
    -------
    VideoResult
        Ctrl-C also stops early and returns what was computed, with
        ``summary["stopped"] = "interrupted"``.
    """
    if m_per_px is not None and not (m_per_px > 0 and math.isfinite(m_per_px)):
        raise FlowdirError(f"scale must be > 0 metres per pixel; got {m_per_px!r}")
    reference = options.get("reference", "right-ccw")
    src = open_source(
        source,
        **{
            k: options.pop(k)
            for k in ("fps", "start", "end", "step", "scale", "max_frames")
            if k in options
        },
        color=annotate is not None,
    )
    expected = src.info.frames
    if expected is not None:
        step = src.opts.step
        expected = max(0, (expected - 1) // step)
    meta = {
        "flowdir.reference": reference,
        "flowdir.source": src.info.name,
        "flowdir.method": str(options.get("method", "fast")),
    }
    writer = RowWriter(out, ROW_COLUMNS, metadata=meta) if out else None
    annot = None
    rows: list[dict[str, Any]] = []
    series: dict[str, list[float]] = {"t": [], "dt": [], "d": [], "s": [], "sm": []}
    problems: list[StreamProblem] = []
    trackers: dict[str, AlertTracker] = {}
    stopped = None
    unit = "px/s"
    t_start = time.perf_counter()
    try:
        for p in track(
            src,
            keep_flow=annotate is not None,
            problems=problems,
            alert_trackers=trackers,
            **options,
        ):
            prow = p.rows(m_per_px=m_per_px)
            if writer is not None:
                writer.write(prow)
            if keep_rows:
                rows.extend(prow)
            series["t"].append(p.t)
            series["dt"].append(p.dt)
            series["d"].append(p.stats.dominant_direction)
            series["s"].append(p.stats.speed_median)
            series["sm"].append(p.smoothed_direction)
            unit = p.stats.speed_unit
            if annotate is not None and p.frames is not None and p.flow is not None:
                if annot is None:
                    annot = AnnotatedWriter(
                        Path(annotate), src.info.width, src.info.height, src.info.fps
                    )
                from .. import viz

                img = viz.annotate_frame(
                    p.frames[0].color, p.flow, p.stats, t=p.t, alert=p.alerts.get("frame", False)
                )
                annot.write(img, p.t)
            if progress is not None:
                progress(p.index + 1, expected)
            if cancel is not None and cancel.is_set():
                stopped = "cancelled"
                break
    except KeyboardInterrupt:
        stopped = "interrupted"
    finally:
        if writer is not None:
            writer.close()
        if annot is not None:
            annot.close()
    elapsed = time.perf_counter() - t_start
    evs = sorted(
        (e for tr in trackers.values() for e in tr.finish()), key=lambda e: (e.start, e.scope)
    )
    ev_dicts = [e.to_dict() for e in evs]
    if events is not None:
        write_rows(events, ev_dicts, columns=EVENT_COLUMNS)
    summary = summarize(
        series["t"],
        series["dt"],
        series["d"],
        series["s"],
        reference=reference,
        speed_unit=unit,
        events=[e for e in evs if e.scope == "frame"],
    )
    summary["alerts"] = len(evs)
    summary.update(
        {
            "source": src.info.name,
            "method": options.get("method", "fast"),
            "fps_processed": len(series["t"]) / elapsed if elapsed > 0 else None,
            "seconds": elapsed,
            "stopped": stopped,
            "problem": str(problems[0]) if problems else None,
        }
    )
    if m_per_px is not None:
        summary["speed_m_s"] = summary["speed"] * m_per_px
        summary["speed_km_h"] = summary["speed"] * m_per_px * 3.6
    if plot is not None and series["t"]:
        from .. import viz

        viz.timeline(
            rows if keep_rows else _series_rows(series, reference, unit),
            events=ev_dicts,
            path=plot,
            title=src.info.name,
        )
    return VideoResult(summary, rows, ev_dicts, str(problems[0]) if problems else None)
