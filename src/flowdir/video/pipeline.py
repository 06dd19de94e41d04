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
from ..field import FlowField, FlowStats, grid_regions
from ..motion import FlowdirError
from .annotate import AnnotatedWriter
from .options import AnalysisOptions, OptionError, check_in_frame, resolve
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
    options: AnalysisOptions | None = None,
    *,
    keep_flow: bool = False,
    color: bool = False,
    problems: list[StreamProblem] | None = None,
    alert_trackers: dict[str, AlertTracker] | None = None,
    **kwargs: Any,
) -> Iterator[PairResult]:
    """Direction and speed for each pair of consecutive frames of a video, streaming.

    Parameters
    ----------
    source : str, int, Path or an opened source
        See :func:`open_source` (an opened source keeps its own range options).
    options : AnalysisOptions, optional
        What to read, how to analyse, what to report (see :class:`AnalysisOptions`:
        method, params, reference, regions, grid, expect, camera, compensate,
        noise_floor, smooth, stats_step, workers, fps, start, end, step, scale,
        max_frames …).
    **kwargs
        Option fields, as keywords (``method="fast", expect=…``): they build the
        options, or replace those fields of ``options``. Any other keyword is a
        parameter of the method (added to ``params``).
    keep_flow : bool
        Attach each pair's FlowField and frames to its result (annotated video).
    color : bool
        Also decode RGB (see :func:`open_source`).
    problems : list, optional
        Receives a :class:`StreamProblem` if the source breaks off mid-stream; the
        results up to there have been yielded. Without it the problem is raised.
    alert_trackers : dict, optional
        Receives the :class:`AlertTracker` of each scope, to read events after.

    Yields
    ------
    PairResult

    Raises
    ------
    OptionError
        A bad option (``.field`` names it), on the first ``next()``.
    """
    o = resolve(options, kwargs)
    method, params, reference, camera = o.method, dict(o.params), o.reference, o.camera
    regions, grid, expect, compensate = o.regions, o.grid, o.expect, o.compensate
    noise_floor, smooth, stats_step, workers = o.noise_floor, o.smooth, o.stats_step, o.workers
    fps, start, end, step, scale, max_frames = o.fps, o.start, o.end, o.step, o.scale, o.max_frames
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
        check_in_frame(r, shape)  # a region (partly) outside the frame: an error now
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
            if not cur.t > prev.t:  # no time after the frame before: skip it, and count it
                why = "repeated_timestamp" if cur.t == prev.t else "out_of_order"
                src.skipped[why] = src.skipped.get(why, 0) + 1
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


def _expected_pairs(src: _Source) -> int | None:
    """The pairs a source will give with its start, end, step and max_frames (None: unknown)."""
    info, o = src.info, src.opts
    rate = src.index_rate or info.fps
    kept = None  # frames kept
    if info.frames is not None and (rate or (o.start is None and o.end is None)):
        first = math.ceil(o.start * rate - 1e-6) if o.start and rate else 0
        left = info.frames - first
        kept = (left - 1) // o.step + 1 if left > 0 else 0
        if o.end is not None and rate:
            # kept frames before `end`, and the one at or after it that closes the last pair
            before = max(0, math.ceil((math.ceil(o.end * rate - 1e-6) - first) / o.step))
            kept = min(kept, before + 1)
    if o.max_frames is not None:
        kept = o.max_frames if kept is None else min(kept, o.max_frames)
    return None if kept is None else max(0, kept - 1)


def _warnings(src: _Source, o: AnalysisOptions) -> list[str]:
    """What the user should know about the run: frames skipped or retimed, options changed."""
    out = list(getattr(o, "notices", ()))
    sk = {k: v for k, v in src.skipped.items() if v}
    if sk:
        words = {
            "repeated_timestamp": "the same time as the frame before",
            "out_of_order": "a time before the frame before",
        }
        why = ", ".join(f"{v} with {words.get(k, k)}" for k, v in sk.items())
        out.append(f"{sum(sk.values())} frame(s) skipped: {why}")
    if src.retimed:
        out.append(
            f"{src.retimed} frame(s) came with out-of-order timestamps; their times were "
            "put in order"
        )
    return out


def analyze_video(
    source: str | int | Path,
    options: AnalysisOptions | None = None,
    *,
    out: str | Path | None = None,
    events: str | Path | None = None,
    annotate: str | Path | None = None,
    plot: str | Path | None = None,
    keep_rows: bool = True,
    progress: ProgressFn | None = None,
    cancel: threading.Event | None = None,
    **kwargs: Any,
) -> VideoResult:
    """Analyse a whole video: per-pair rows, alerts, a summary, files.

    Parameters
    ----------
    source : str, int or Path
        See :func:`open_source`.
    options : AnalysisOptions, optional
        What to read, how to analyse, what to report (``m_per_px`` adds m/s and
        km/h to the rows and the summary).
    out : path, optional
        Per-pair rows as ``.csv``, ``.jsonl`` or ``.parquet`` (written as they come).
    events : path, optional
        Alerts as ``.csv``, ``.jsonl`` or ``.parquet``.
    annotate : path, optional
        A video (``.mp4``) with arrows and a compass drawn on every pair's first frame.
    plot : path, optional
        A PNG timeline of direction and speed with alerts shaded.
    keep_rows : bool
        Keep every row in memory for ``VideoResult.rows`` (off for very long inputs
        when only files are wanted; memory then stays bounded).
    progress : callable, optional
        ``progress(pairs_done, pairs_expected_or_None)`` after each pair.
    cancel : threading.Event, optional
        Set it to stop early; what was computed is kept (``summary["stopped"]``).
    **kwargs
        Option fields as keywords (``method``, ``expect``, ``m_per_px``, ``start`` …),
        building the options or replacing those fields of ``options``; any other
        keyword is a parameter of the method, as for :func:`track`.

    Returns
    -------
    VideoResult
        Ctrl-C also stops early and returns what was computed, with
        ``summary["stopped"] = "interrupted"``.

    Raises
    ------
    OptionError
        A bad option (``.field`` names it), before anything is read.
    """
    o = resolve(options, kwargs)
    if plot is not None:  # a picture format the suffix names, before the work
        from .. import viz

        try:
            viz.picture_format(plot)
        except FlowdirError as exc:
            raise OptionError("plot", str(exc)) from None
    m_per_px = o.m_per_px
    reference = o.reference
    src = open_source(
        source,
        fps=o.fps,
        start=o.start,
        end=o.end,
        step=o.step,
        scale=o.scale,
        max_frames=o.max_frames,
        color=annotate is not None,
    )
    expected = _expected_pairs(src)
    meta = {
        "flowdir.reference": reference,
        "flowdir.source": src.info.name,
        "flowdir.method": str(o.method),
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
            o,
            keep_flow=annotate is not None,
            problems=problems,
            alert_trackers=trackers,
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
            "method": o.method,
            "fps_processed": len(series["t"]) / elapsed if elapsed > 0 else None,
            "seconds": elapsed,
            "stopped": stopped,
            "problem": str(problems[0]) if problems else None,
            "frames_skipped": dict(src.skipped),
            "frames_retimed": src.retimed,
            "warnings": _warnings(src, o),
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
