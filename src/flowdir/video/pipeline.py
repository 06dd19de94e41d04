"""The streaming pipeline: frames in, one result per pair out.

:func:`track` turns consecutive frames into one :class:`~flowdir.video.PairResult`
per pair, holding a bounded number of frames in memory whatever the length of the
input (decoding in a thread ahead, ``workers`` pairs in flight at once).
:func:`analyze_video` runs it over a whole source and writes the rows, events,
annotated video and timeline; :func:`replay` recomputes smoothing and alerts from
stored rows, so pieces of one video analysed apart stitch into one pass.

Per pair, in a worker thread: the flow, what the camera did and what moves
against it (:func:`flowdir.moving.scene_motion`: the background's motion is the
camera's, the frames' evidence of motion relative to it), the statistics of the
moving pixels (:meth:`~flowdir.field.FlowField.statistics` with ``moving=``), the moving objects
(:func:`flowdir.objects.segment`) and each counting line's flux. In pair order:
the persistence gate (a pair whose kept moving area is under ``min_area`` is
*still*: no direction, speed 0, no objects, no alerts), the tracks, the line
crossings, the smoothing and the alerts (per scope, and per track against the
frame's expectation).

Frames may be processed resized (``scale``); every position, size and speed that
comes in or goes out is in the source's pixels: regions, lines and ``noise_floor``
are converted to the processed frames, flow statistics and objects back
(displacements × 1/scale).
"""

from __future__ import annotations

import collections
import math
import os
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .._results import RowWriter, write_rows
from ..field import CameraMotion, FlowField, FlowStats, Region, _Sampled, grid_regions
from ..motion import FlowdirError
from ..objects.lines import CountingLine
from ..objects.stage import COUNT_COLUMNS, OBJECT_COLUMNS, ObjectStage, to_source
from .annotate import AnnotatedWriter
from .memory import fit_frames
from .options import AnalysisOptions, OptionError, check_in_frame, check_line_in_frame, resolve
from .results import (
    EVENT_COLUMNS,
    ROW_COLUMNS,
    PairResult,
    SummaryColumns,
    VideoResult,
    _series_rows,
    _stats_to_source,
    summarize_rows,
)
from .sources import Frame, StreamProblem, _Prefetch, _Source, open_source, prefetch_depth
from .temporal import AlertTracker, Temporal, _expectations, replay

__all__ = [
    "COUNT_COLUMNS",
    "OBJECT_COLUMNS",
    "STATS_SAMPLES",
    "ProgressFn",
    "analyze_video",
    "replay",
    "track",
]

#: Statistics are taken on a regular subsample of about this many pixels (the flow
#: itself stays full size): medians and circular means of 25 000 samples are as
#: good as of millions, at a fraction of the time.
STATS_SAMPLES = 25_000


ProgressFn = Callable[[int, int | None], None]


def _scope_values(s: FlowStats) -> tuple[Any, ...]:
    """A scope's :meth:`Temporal.update` values, as its row holds them (source px)."""
    o = s.objects
    area = getattr(s, "moving_area", None)
    return (
        s.dominant_direction,
        s.speed_median,
        s.moving_fraction,
        None if o is None else o.dominant_direction,
        None if o is None else o.speed_median,
        None if area is None else float(area),
    )


def _scaled_region(r: Region, s: float) -> Region:
    """A region in source pixels on frames resized by ``s``."""
    if s == 1:
        return r
    if r.rect is not None:
        x, y, w, h = r.rect
        x0, y0 = round(x * s), round(y * s)
        rect = (x0, y0, max(1, round((x + w) * s) - x0), max(1, round((y + h) * s) - y0))
        return Region(r.name, rect, None)
    return Region(r.name, None, tuple((px * s, py * s) for px, py in r.polygon or ()))


def _object_cells(
    evidence: Any, flow: FlowField, threshold: float = 2.0, min_area: float = 500.0
) -> Any:
    """Cells objects are made of (on the evidence grid): the confirmed moving cells,
    and regions the evidence missed entirely that changed beyond the noise where the
    flow moves half a pixel or more.

    A fast object's dense flow can be too short (``fast`` smooths it) to *explain*
    the change anywhere on it, so the evidence misses it; that the frames changed
    there and the flow moves is enough for the segmentation, whose Lucas–Kanade
    refinement measures the true velocity. Where the evidence holds or comes near
    (8 cells) a changed region, or the region is over 64 px long (the dense flow
    of a big body is not smoothed away) or under ``min_area`` px² (flicker), only
    the evidence counts: the rest is the flow smeared into the road a
    big body uncovers or covers, which would stretch the object. Only objects (and
    the lines' flux) are made of these cells: the still verdict
    (:class:`~flowdir.moving.Persistence`) reads the evidence alone.
    """
    from ..moving import MIN_NOISE

    st = evidence.step
    mask = evidence.mask
    null = evidence.null_residual
    h, w = null.shape
    # Only cells the evidence left out can be added: test the flow there alone (a few
    # hundred cells, not the grid), read at the cells' pixels (step·j, step·i).
    changed = null > np.float32(threshold * max(float(evidence.noise), MIN_NOISE))
    ys, xs = np.divmod(np.flatnonzero(changed & ~mask), w)  # 2-D nonzero is 7× slower
    fx, fy = flow.dx[ys * st, xs * st], flow.dy[ys * st, xs * st]
    fast = fx * fx + fy * fy > 0.25
    ys, xs = ys[fast], xs[fast]
    if ys.size == 0:
        return mask  # the wide cells are the evidence's: every component is held
    # A component the evidence covers or comes near (within 8 cells) is held: the
    # evidence speaks for the mover there, the rest is its smear or its shadow. Only
    # components wholly outside `near` can be added, so only those are measured.
    wide = mask.copy()
    wide[ys, xs] = True
    if mask.any():
        far = ~cv2.dilate(mask.view(np.uint8), np.ones((17, 17), np.uint8)).view(bool)[ys, xs]
        ys, xs = ys[far], xs[far]
        if ys.size == 0:
            return mask
    # 16-bit labels are 3× faster to count; 8-connected components of an h×w grid
    # number at most ⌈h/2⌉·⌈w/2⌉
    ltype = cv2.CV_16U if -(-h // 2) * -(-w // 2) < 1 << 16 else cv2.CV_32S
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(
        wide.view(np.uint8), 8, ltype, cv2.CCL_DEFAULT
    )
    lab = labels[ys, xs]
    # wholly outside `near`: all its cells are among the candidates
    free = np.bincount(lab, minlength=n) == stats[:, cv2.CC_STAT_AREA]
    # and not big (over 64 px: the flow of a big body is not smoothed away) nor
    # under min_area (flicker)
    big = np.maximum(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT]) * st > 64
    free &= ~big & (stats[:, cv2.CC_STAT_AREA] * st * st >= min_area)
    keep = free[lab]
    if not keep.any():
        return mask
    out = mask.copy()
    out[ys[keep], xs[keep]] = True
    return out


def _cells_at(cells: Any, step: int, shape: tuple[int, int]) -> Any:
    """A cell grid's mask at full resolution ``shape``: pixel (x, y) is cell
    (x // step, y // step), False past the grid. Nearest-neighbour resizing by a whole
    factor repeats each cell exactly, at half np.repeat's cost."""
    hc, wc = cells.shape
    up = cells
    if step > 1:
        up = cv2.resize(
            cells.view(np.uint8), (wc * step, hc * step), interpolation=cv2.INTER_NEAREST
        ).view(bool)
    h, w = shape
    if up.shape == (h, w):
        return up
    full = np.zeros((h, w), bool)
    up = up[:h, :w]
    full[: up.shape[0], : up.shape[1]] = up
    return full


def _camera_moves(cam: CameraMotion | None) -> bool:
    """Whether the pair's camera reading says the camera itself moved."""
    return cam is not None and cam.kind != "still"


def track(
    source: str | int | Path | _Source,
    options: AnalysisOptions | None = None,
    *,
    keep_flow: bool = False,
    color: bool = False,
    problems: list[StreamProblem] | None = None,
    alert_trackers: dict[str, AlertTracker] | None = None,
    stage: ObjectStage | None = None,
    object_alerts: dict[int, AlertTracker] | None = None,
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
    stage : ObjectStage, optional
        The tracks, line counts and flux, to read after (one is made otherwise).
    object_alerts : dict, optional
        Receives, by track id, the :class:`AlertTracker` of each confirmed track
        judged against the frame's expectation (its events are per-object alerts).

    Each result also has ``still`` (the pair counts as still: nothing moved enough),
    ``objects`` (this pair's object rows, :data:`OBJECT_COLUMNS`, confirmed tracks
    only) and ``tracks`` (the confirmed :class:`~flowdir.objects.Track` s matched).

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
    from ..moving import Persistence, scene_motion
    from ..objects.segment import segment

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
    # positions, sizes and speeds are in source pixels; the frames are resized by s
    s = 1.0 if scale is None else float(scale)
    k = 1.0 / s
    src_shape = (round(shape[0] * k), round(shape[1] * k))
    for r in regions:
        check_in_frame(r, src_shape)  # a region (partly) outside the frame: an error now
    for ln in o.lines:
        check_line_in_frame(ln, src_shape)
    regs = [_scaled_region(r, s) for r in regions] + (grid_regions(shape, *grid) if grid else [])
    names = [r.name or r.label for r in regs]
    if len(set(names)) != len(names) or "frame" in names:
        raise FlowdirError(
            "regions need distinct names, and 'frame' is reserved for the whole frame"
        )
    if stats_step is None:
        stats_step = max(1, math.ceil(math.sqrt(shape[0] * shape[1] / STATS_SAMPLES)))
    named = dict(zip(names, regs, strict=True))
    nf = None if noise_floor is None else noise_floor * s  # processed px
    lines_px = [CountingLine(ln.name, ln.x1 * s, ln.y1 * s, ln.x2 * s, ln.y2 * s) for ln in o.lines]
    if stage is None:
        stage = ObjectStage(o.lines, reference=reference, count_bin=o.count_bin, tracking=o.objects)
    gate = Persistence(min_area=o.min_area * s * s)  # evidence areas are processed px²
    frame_expect = _expectations(expect, ["frame", *names]).get("frame")
    per_track: dict[int, AlertTracker] = {} if object_alerts is None else object_alerts
    temporal = Temporal(
        _expectations(expect, ["frame", *names]),
        smooth=smooth,
        reference=reference,
        compensate=compensate,
        min_area=o.min_area,
        min_speed=o.min_speed,
    )
    if alert_trackers is not None:
        alert_trackers.update(temporal.trackers)

    def analyse(
        flow: FlowField, evidence: Any, cam: CameraMotion | None
    ) -> tuple[FlowStats, dict[str, FlowStats]]:
        """What moves on screen: with a still camera, the pixels the frames confirm move
        (against its sway); with a moving one, every pixel above the flow's noise floor,
        the camera's motion and the objects' motion relative to it apart (``.camera``,
        ``.objects``): a pan is motion on screen, not a still scene."""
        # the flow is read once on the statistics' grid, for the frame and every region
        moves = _camera_moves(cam)
        grid = _Sampled(
            flow,
            stats_step,
            moving=None if moves else evidence.mask,
            moving_step=evidence.step,
            relative=evidence.mask,
        )
        stats = grid.statistics(reference=reference, noise_floor=nf, camera=cam)
        per_region = {
            n: _stats_to_source(
                grid.statistics(reference=reference, noise_floor=stats.noise_floor, region=r), k
            )
            for n, r in named.items()
        }
        return _stats_to_source(stats, k), per_region

    def judge(tr: Any, t: float) -> None:
        """Feed a confirmed track's newest direction to its own alert state machine."""
        if frame_expect is None:
            return
        alert = per_track.get(tr.id)
        if alert is None:  # confirmed now: replay what it did while tentative
            alert = per_track[tr.id] = AlertTracker(frame_expect, "frame", reference)
            still_open[tr.id] = None
            for r in tr.history:
                alert.update(r["t"], r["direction"], r["speed"])
        else:
            r = tr.history[-1]
            alert.update(r["t"], r["direction"], r["speed"])
        last_seen[tr.id] = tr.last_t

    last_seen: dict[int, float] = {}  # confirmed track id → its last matched time
    # tracks whose alert machine is not closed yet, in order (the closed ones are not
    # looked at again: a long video's thousands of tracks cost nothing per pair)
    still_open: dict[int, None] = dict.fromkeys(per_track)

    def close_ended() -> None:
        """A track that ended (finished, or merged into an older one) closes its open
        alert at its last time: only a track alive at the clip's end leaves one open."""
        alive = {tr.id for tr in stage.tracker.live}
        for tid in [t for t in still_open if t not in alive]:
            per_track[tid].close(last_seen[tid])
            del still_open[tid]

    moving_at: dict[int, bool] = {}  # the gate's verdict per pair index
    chosen: dict[int, tuple[Any, ...]] = {}  # the reading kept per pair index
    confident = ["still"]  # the camera's latest unambiguous kind

    def choose(index: int, result: tuple[Any, ...]) -> tuple[Any, ...]:
        """The pair's reading, in pair order: an ambiguous moving camera after a
        confidently still one is read as still (a camera does not start to pan in the
        pair where the split is unclear: a big mover hid the background)."""
        if index not in chosen:
            _, main, alt = result
            cam = main[4]
            if alt is not None and confident[0] == "still":
                main = alt
            elif cam is not None and not cam.ambiguous:
                confident[0] = cam.kind
            chosen[index] = main
            chosen.pop(index - 2, None)
        return chosen[index]

    def gate_at(index: int, evidence: Any) -> bool:
        if index not in moving_at:
            gate.update(evidence)
            moving_at[index] = gate.moving
            moving_at.pop(index - 2, None)
        return moving_at[index]

    def finish(job: tuple[Any, ...], nxt: tuple[Any, ...] | None) -> PairResult:
        index, prev, cur, fut = job
        result = fut.result()
        flow = result[0]
        (stats, per_region), evidence, objs, flux, cam = choose(index, result)
        # Persistence keeps motion that the pair before confirms; the next pair's
        # verdict confirms this one too, so the first pair of a motion is not lost.
        moving = gate_at(index, evidence)
        if nxt is not None:
            moving = gate_at(nxt[0], choose(nxt[0], nxt[3].result())[1]) or moving
        # a moving camera moves the whole picture: the pair is not still, even when
        # nothing moves against the background (objects and the gate see that part)
        still = not (moving or _camera_moves(cam))
        dt = cur.t - prev.t
        if still:
            stats = stats.still()
            per_region = {n: st.still() for n, st in per_region.items()}
            objs, flux = [], None
        live, crossings = stage.update(objs, t=prev.t, dt=dt, flux=flux)
        for tr in live:
            judge(tr, prev.t)
        close_ended()
        values = {"frame": _scope_values(stats)}
        values.update((n, _scope_values(st)) for n, st in per_region.items())
        smoothed, alerts = temporal.update(prev.t, values)
        p = PairResult(
            index,
            prev.t,
            dt,
            prev.index,
            stats,
            per_region,
            smoothed,
            alerts,
            flow if keep_flow else None,
            (prev, cur) if keep_flow else None,
        )
        p.still = still  # type: ignore[attr-defined]
        p.tracks = live  # type: ignore[attr-defined]
        p.objects = stage.rows(  # type: ignore[attr-defined]
            live, crossings, t=prev.t, pair=index, frame=prev.index, speed_unit=stats.speed_unit
        )
        return p

    # Decoding runs in a thread a few frames ahead; `workers` pairs are in flight at
    # once, each computing its flow and statistics in a pool thread (OpenCV and numpy
    # release the GIL). OpenCV's own threads split one small DIS problem poorly, so
    # whole pairs side by side use the cores better; results are taken in order.
    n_workers = max(1, int(workers if workers is not None else (os.cpu_count() or 1)))

    def bundle(
        flow: FlowField, prev: Frame, cur: Frame, scene: Any, before: Frame | None
    ) -> tuple[Any, ...]:
        """One reading of the pair: statistics, evidence, objects and flux (objects'
        velocities over two intervals with the frame ``before``: frames jitter)."""
        evidence, cam = scene.evidence, scene.camera
        objs: list[Any] = []
        cells = _object_cells(evidence, flow) if (o.objects or lines_px) else evidence.mask
        if o.objects and cells.any():
            objs = [
                to_source(ob, k)
                for ob in segment(
                    flow,
                    mask=cells,
                    mask_step=evidence.step,
                    min_area=o.min_area * s * s,
                    min_speed=o.min_speed * s,
                    frames=(prev.gray, cur.gray),
                    before=None if before is None else (before.gray, prev.t - before.t),
                    reference=reference,
                    max_share=0.5,
                    camera=None if cam is None or cam.kind == "still" else cam,
                )
            ]
        flux = None
        if lines_px:
            full = _cells_at(cells, evidence.step, flow.shape)
            flux = {ln.name: tuple(v * k * k for v in ln.flux(flow, mask=full)) for ln in lines_px}
        return analyse(flow, evidence, cam), evidence, objs, flux, cam

    def solve(prev: Frame, cur: Frame, before: Frame | None) -> tuple[Any, ...]:
        flow = estimate(prev.gray, cur.gray, method=method, dt=cur.t - prev.t, **params)
        # the camera's motion is the background's; the evidence is motion against it
        scene = scene_motion(prev.gray, cur.gray, flow, camera=camera, reference=reference)
        main = bundle(flow, prev, cur, scene, before)
        alt = None
        cam = scene.camera
        if cam is not None and cam.ambiguous and cam.kind != "still":
            # unsure whether the camera moved: also read the pair as a fixed camera's,
            # for finish() to choose from the camera's recent confident verdicts
            fixed = scene_motion(prev.gray, cur.gray, flow, camera=None, reference=reference)
            alt = bundle(flow, prev, cur, fixed, before)
        # a finished pair waits in `in_flight` for its turn: without the annotated video
        # its flow (16 MB at 1080p) is not needed any more
        return (flow if keep_flow else None), main, alt

    # at most PREFETCH_BYTES of frames ahead; large frames' buffers mmap'd (memory.py)
    frames = _Prefetch(src, prefetch_depth(src.info, src.opts.color))
    fit_frames(src.info.width, src.info.height)
    pool = ThreadPoolExecutor(n_workers, thread_name_prefix="flowdir-pair")
    cv_threads = cv2.getNumThreads()
    if n_workers > 1:
        cv2.setNumThreads(1)  # restored below; whole pairs side by side use the cores
    in_flight: collections.deque[tuple[int, Frame, Frame, Any]] = collections.deque()
    pair = 0
    try:
        it = iter(frames)
        prev = next(it, None)
        before = None
        if prev is None:
            raise FlowdirError(f"{src.info.name}: no frames in the chosen range")
        for cur in it:
            if not cur.t > prev.t:  # no time after the frame before: skip it, and count it
                why = "repeated_timestamp" if cur.t == prev.t else "out_of_order"
                src.skipped[why] = src.skipped.get(why, 0) + 1
                continue
            in_flight.append((pair, prev, cur, pool.submit(solve, prev, cur, before)))
            if len(in_flight) > n_workers:
                job = in_flight.popleft()
                yield finish(job, in_flight[0] if in_flight else None)
            pair += 1
            before, prev = prev, cur
        while in_flight:
            job = in_flight.popleft()
            yield finish(job, in_flight[0] if in_flight else None)
    except StreamProblem as exc:
        while in_flight:
            job = in_flight.popleft()
            yield finish(job, in_flight[0] if in_flight else None)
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
            "stale": "a newer camera frame waiting (processing behind the camera)",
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
    objects_out: str | Path | None = None,
    counts_out: str | Path | None = None,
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
    objects_out : path, optional
        One row per confirmed track's detection per pair (:data:`OBJECT_COLUMNS`,
        source pixels, px/s) as ``.csv``, ``.jsonl`` or ``.parquet``; needs
        ``objects`` on.
    counts_out : path, optional
        The lines' counts and flux per ``count_bin`` seconds (:data:`COUNT_COLUMNS`).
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
    if objects_out is not None and not o.objects:
        raise OptionError("objects", "object rows need objects on (not with no objects)")
    if counts_out is not None and not o.lines:
        raise OptionError("line", "line counts need at least one counting line")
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
        "flowdir.units": "source pixels (y down), px/s, px²",
    }
    # Parquet row groups of 1024 rows: its writer holds a group's dicts (≈2 kB a row)
    writer = RowWriter(out, ROW_COLUMNS, metadata=meta, group_rows=1024) if out else None
    obj_writer = RowWriter(objects_out, OBJECT_COLUMNS, metadata=meta) if objects_out else None
    stage = ObjectStage(o.lines, reference=reference, count_bin=o.count_bin, tracking=o.objects)
    object_alerts: dict[int, AlertTracker] = {}
    annot = None
    summary_cols = SummaryColumns()  # what the summary reads of the rows (8 B a value)
    rows: list[dict[str, Any]] = []
    # the timeline's series, kept only where no rows are (5 list slots a pair otherwise)
    series: dict[str, list[float]] = {"t": [], "d": [], "s": [], "sm": []}
    pairs_done = 0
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
            stage=stage,
            object_alerts=object_alerts,
        ):
            prow = p.rows(m_per_px=m_per_px)
            if writer is not None:
                writer.write(prow)
            if obj_writer is not None and p.objects:  # type: ignore[attr-defined]
                obj_writer.write(p.objects)  # type: ignore[attr-defined]
            summary_cols.append(prow[0])
            summary_cols.add_objects(p.objects)  # type: ignore[attr-defined]
            if keep_rows:
                rows.extend(prow)
            pairs_done += 1
            if plot is not None and not keep_rows:
                series["t"].append(p.t)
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

                # what the drawing reads is read here (the flow at the arrows' points, the
                # tracks, the counts), the drawing is done in the encoder's thread: this
                # thread hands the workers their next pairs, which wait while it draws
                draw = viz.annotation(
                    p.frames[0].color,
                    p.flow,
                    p.stats,
                    t=p.t,
                    alert=p.alerts.get("frame", False),
                    tracks=p.tracks,  # type: ignore[attr-defined]
                    lines=stage.counter.lines,
                    line_counts=stage.counter,
                    still=p.still,  # type: ignore[attr-defined]
                    coords_scale=1.0 if o.scale is None else float(o.scale),
                )
                annot.write(draw, p.t)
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
        if obj_writer is not None:
            obj_writer.close()
        if annot is not None:
            annot.close()
    elapsed = time.perf_counter() - t_start
    stage.finish()
    tagged = [(e, None) for tr in trackers.values() for e in tr.finish()]
    tagged += [(e, tid) for tid, tr in object_alerts.items() for e in tr.finish()]
    tagged.sort(key=lambda x: (x[0].start, x[0].scope, x[1] or 0))
    evs = [e for e, tid in tagged if tid is None]  # the frame's and regions' alerts
    # the result's events are the frame's and regions' (replay() recomputes them from
    # rows); the events file also has the per-object alerts, with their track_id
    ev_dicts = [e.to_dict() for e in evs]
    if events is not None:
        cols = EVENT_COLUMNS if "track_id" in EVENT_COLUMNS else (*EVENT_COLUMNS, "track_id")
        write_rows(events, [{**e.to_dict(), "track_id": tid} for e, tid in tagged], columns=cols)
    if counts_out is not None:
        write_rows(counts_out, stage.count_rows(), columns=COUNT_COLUMNS)
    summary = summarize_rows(
        summary_cols,
        reference=reference,
        speed_unit=unit,
        events=[e for e in evs if e.scope == "frame"],
        objects=summary_cols.object_speeds if o.objects else None,
    )
    summary["alerts"] = len(evs)
    summary["object_alerts"] = len(tagged) - len(evs)
    summary.update(
        {
            "lines": stage.lines_summary(),
            "flux": stage.flux_summary(),
            "tracks": stage.tracks_summary() if o.objects else [],
            "objects": {"on": o.objects, "rows": stage.rows_written},
        }
    )
    summary.update(
        {
            "source": src.info.name,
            "method": o.method,
            "fps_processed": pairs_done / elapsed if elapsed > 0 else None,
            "seconds": elapsed,
            "stopped": stopped,
            "problem": str(problems[0]) if problems else None,
            "frames_skipped": dict(src.skipped),
            "frames_retimed": src.retimed,
            "warnings": _warnings(src, o) + summary["warnings"],
        }
    )
    if m_per_px is not None:
        summary["speed_m_s"] = summary["speed"] * m_per_px
        summary["speed_km_h"] = summary["speed"] * m_per_px * 3.6
    if plot is not None and pairs_done:
        from .. import viz

        viz.timeline(
            rows if keep_rows else _series_rows(series, reference, unit),
            events=ev_dicts,
            path=plot,
            title=src.info.name,
        )
    return VideoResult(summary, rows, ev_dicts, str(problems[0]) if problems else None)
