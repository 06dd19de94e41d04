"""The presets ``fast``, ``balanced`` and ``accurate``: measured points on the speed/accuracy front.

Each preset is one configuration of :func:`pipeline`: an estimator (DIS with tuned
knobs on the frames, or on half-resolution copies, or DeepFlow on enlarged frames), then
optional variational refinement and an image-guided weighted median. The configurations were
chosen by ``bench/tune_presets.py`` on the 8 Middlebury training pairs (all together,
checked leave-one-sequence-out and on the synthetic suite).
Mean normalisation of DIS patches stays on although Middlebury does not need it:
under an illumination ramp (``tune_presets.py check``) turning it off costs 8 px.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..motion import FlowdirError
from . import large as _large
from . import opencv, refine

__all__ = ["PRESETS", "Preset", "pipeline"]

Flow = NDArray[np.float32]


def _estimator(name: str, dis: Mapping[str, Any] | None, guess: Flow | None) -> refine.Solver:
    if name == "dis":
        return functools.partial(opencv.dis, **(dis or {}), initial=guess)
    if name != "deepflow":
        raise FlowdirError(
            f"pipeline estimator={name!r} is not allowed; choose one of: dis, deepflow"
        )
    if guess is not None:
        raise FlowdirError("pipeline: deepflow takes no initial flow; use estimator='dis'")
    return opencv.deepflow


def pipeline(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    *,
    initial: Mapping[str, Any] | None = None,
    half_resolution: bool = False,
    estimator: str = "dis",
    dis: Mapping[str, Any] | None = None,
    upscale: float = 1.0,
    refine_scale: float | None = None,
    refinement: Mapping[str, Any] | None = None,
    median: Mapping[str, Any] | None = None,
    small: Mapping[str, Any] | None = None,
    large: Mapping[str, Any] | None = None,
) -> Flow:
    """Flow from a configurable chain of stages, on 8-bit gray frames.

    Parameters
    ----------
    frame0, frame1 : ndarray of uint8, shape (H, W)
    initial : mapping, optional
        Stages of a first :func:`pipeline` run whose flow the DIS estimator starts from
        (its ``initial``): coarse-to-fine across two configurations.
    half_resolution : bool
        Run the estimator on half-resolution copies of the frames
        (:func:`~flowdir.estimators.refine.halved`).
    estimator : {"dis", "deepflow"}
        The first estimate.
    dis : mapping, optional
        Keyword arguments of :func:`flowdir.estimators.opencv.dis`.
    upscale : float
        Run the estimator on frames enlarged by this factor (≥ 1).
    refine_scale : float, optional
        Run variational refinement at this fraction of full resolution (1 or ½).
    refinement : mapping, optional
        Keyword arguments of :func:`flowdir.estimators.refine.variational_refinement`.
    median : mapping, optional
        Keyword arguments of a final :func:`~flowdir.estimators.refine.weighted_median`
        (frame1 is passed for its ``trust``).
    small : mapping, optional
        ``{"below": px, stage: value, ...}``: stages (any of the keywords above) that
        replace these for frames whose longer side is below ``below`` px, where the
        pyramid is too shallow for settings tuned on larger frames.
    large : mapping, optional
        A large-displacement stage, run only when the flow of the stages above leaves
        more than ``above`` of the textured pixels unexplained
        (:func:`~flowdir.estimators.large.unresolved_fraction`):
        ``{"above": fraction, "levels": n, "keep": bool, "candidates": [...]}``. Each
        candidate is ``{"half_resolution": bool, "seeded": bool, "dis": {...}}``: DIS
        (with these keywords, on half-resolution copies or the frames) started, when
        ``seeded``, from :func:`~flowdir.estimators.large.large_displacement` (``levels``);
        the result is :func:`~flowdir.estimators.large.fuse` of the candidates (and of
        the first flow, with ``keep``), pixel by pixel, chosen on copies reduced
        ``2**fuse_levels`` times with a ``size`` px window, then, with ``despeckle``
        (keywords of :func:`~flowdir.estimators.large.despeckle`), median-filtered.

    Returns
    -------
    ndarray of float32, shape (H, W, 2)
        (dx, dy) in px; dy down.
    """
    # ``small`` and ``initial`` name whole configurations: what they leave out takes
    # this function's defaults, not the caller's stages.
    if small is not None and max(frame0.shape[:2]) < small["below"]:
        return pipeline(frame0, frame1, **{k: v for k, v in small.items() if k != "below"})
    if half_resolution and upscale != 1.0:
        raise FlowdirError("pipeline: half_resolution and upscale exclude each other")
    guess = None if initial is None else pipeline(frame0, frame1, **initial)
    solve = _estimator(estimator, dis, guess)
    if half_resolution:
        flow = refine.halved(solve, frame0, frame1)
    elif upscale != 1.0:
        flow = refine.upsampled(solve, frame0, frame1, upscale)
    else:
        flow = solve(frame0, frame1)
    if refine_scale is not None:
        flow = _refine_at(frame0, frame1, flow, refine_scale, refinement or {})
    if median is not None:
        flow = refine.weighted_median(frame0, flow, frame1=frame1, **median)
    if large is not None and _large_motion(frame0, frame1, flow, large):
        flow = _large_stage(frame0, frame1, flow, large)
    return flow


def _large_motion(
    frame0: NDArray[np.uint8], frame1: NDArray[np.uint8], flow: Flow, cfg: Mapping[str, Any]
) -> bool:
    # both shares from one sampling of the frames: this runs on every pair of a video
    fraction, cells = _large.unresolved_shares(frame0, frame1, flow)
    if fraction > cfg["above"]:
        return True
    cells_above = cfg.get("cells_above")
    return cells_above is not None and cells > cells_above


def _large_stage(
    frame0: NDArray[np.uint8], frame1: NDArray[np.uint8], flow: Flow, cfg: Mapping[str, Any]
) -> Flow:
    seed = _large.large_displacement(frame0, frame1, levels=cfg.get("levels", 2))
    flows = [flow] if cfg.get("keep", False) else []
    for cand in cfg["candidates"]:
        kw = dict(cand.get("dis", {}))
        if cand.get("half_resolution", False):
            h, w = cv2.pyrDown(frame0).shape[:2]
            guess = cv2.resize(seed, (w, h), interpolation=cv2.INTER_AREA)
            guess[..., 0] *= w / frame0.shape[1]
            guess[..., 1] *= h / frame0.shape[0]
            init = guess if cand.get("seeded", True) else None
            solve = functools.partial(opencv.dis, **kw, initial=init)
            flows.append(refine.halved(solve, frame0, frame1))
        else:
            init = seed if cand.get("seeded", True) else None
            flows.append(opencv.dis(frame0, frame1, **kw, initial=init))
        then = cand.get("refined")
        if then is not None:
            # The candidate refined by the preset's own later stages, kept beside it.
            f = opencv.dis(frame0, frame1, **then["dis"], initial=flows[-1])
            if then.get("refine_scale") is not None:
                f = _refine_at(frame0, frame1, f, then["refine_scale"], then.get("refinement", {}))
            flows.append(f)
    fused = _large.fuse(
        frame0, frame1, flows, size=cfg.get("size", 31), levels=cfg.get("fuse_levels", 0)
    )
    if cfg.get("despeckle") is not None:
        # Isolated wrong picks (a window where another candidate's residual happened to
        # be lower) go. An image-guided weighted median did it 0.4 px better on fast's
        # full-resolution choice, but at ≈3 s per 1024×436 pair (30× raw DIS fast); on
        # the half-resolution choice (fuse_levels=1) the 5×5 median gains 0.05 px.
        fused = _large.despeckle(fused, **cfg["despeckle"])
    return fused


def _refine_at(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    flow: Flow,
    scale: float,
    kw: Mapping[str, Any],
) -> Flow:
    if scale == 1.0:
        return refine.variational_refinement(frame0, frame1, flow, **kw)
    h, w = frame0.shape[:2]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    small = cv2.resize(flow, size, interpolation=cv2.INTER_AREA) * np.float32(scale)
    a = cv2.resize(frame0, size, interpolation=cv2.INTER_AREA)
    b = cv2.resize(frame1, size, interpolation=cv2.INTER_AREA)
    small = refine.variational_refinement(a, b, small, **kw)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR) / np.float32(scale)


@dataclass(frozen=True)
class Preset:
    """A named configuration of :func:`pipeline`."""

    summary: str
    config: Mapping[str, Any]

    def solver(self, frame0: NDArray[np.uint8], frame1: NDArray[np.uint8], **config: Any) -> Flow:
        return pipeline(frame0, frame1, **config)


# Settings tuned on 584×388 frames fail where the pyramid is shallow (longer side
# < 128 px): fast read a 1.5 px shift of a 64×80 frame as 1.43 px, balanced missed a
# (5, 3) px shift of a 48×64 frame by 4.5 px and accurate (DeepFlow, whose coarsest
# level is fixed at 25 px) by 4.8 px. Such frames cost little whatever is run on them,
# so every preset solves them with DIS medium at full resolution (≤ 10 ms at 127×127):
# median error ≤ 0.02 px on shifts from 0.3 to 6 px of 32×48 to 96×127 textures.
_SMALL: dict[str, Any] = {"below": 128, "dis": {"preset": "medium", "finest_scale": 0}}

# 0.518 px at 1.27–1.36× raw DIS fast's CPU time (bench/accuracy.py --cpu, 2026-12-18:
# the DIS call alone is 1.0–1.15× raw DIS fast's whole estimate; the rest is the
# pyrDown, the resize back and the large-motion check). DIS fast's patches, one gradient
# step per propagation pass and no variational refinement (at half resolution it costs
# more than it gains),
# solved on half-resolution copies made by cv2.pyrDown. DIS's own half-resolution
# level (finest_scale=1) box-filters the frames and gave 0.619 px: the Gaussian is the
# anti-alias filter that was missing. Better on 6 of the 8 sequences (Hydrangea and
# RubberWhale lose 0.02 and 0.01 px), most on Urban3's repetitive facade (1.68 → 1.00
# px), the same on the synthetic suite; and 0.7 ms cheaper per 640×480 pair than a
# Gaussian (σ 0.8 px) before DIS's own half-resolution level (0.528 px).
# Small frames: see _SMALL.
_FAST_DIS = {"preset": "fast", "finest_scale": 0, "descent_iterations": 2, "refine_iterations": 0}

# The large-displacement stage (estimators/large.py) runs where the flow leaves more
# than 40% of the textured pixels unexplained: on the 8 Middlebury pairs fast leaves
# 3–32% (Grove3 the most), on MPI-Sintel pairs with 100+ px motion 45–60%, on a
# 48 px whole-frame shift 69%; so on small motion it costs one sampled check
# (large.unresolved_shares: ≈0.5 ms CPU per 640×480 pair).
_LARGE_AT = 0.4

# Motion of one fast object leaves the whole-frame share low (MPI-Sintel cave_4, 32 px
# limbs: 0.20) but most textured pixels of some cells unexplained: the stage also runs
# where more than 4% of the 64 px cells have over half their textured pixels
# unexplained (large.unresolved_cells). cave_4: 6–7%; the 8 Middlebury pairs 0–2%
# (Urban3 with fast's flow the most), the synthetic suite 0.
_CELLS_AT = 0.04

# The fusion's outlier filter (large.despeckle): a 5×5 median that only replaces vectors
# it moves by more than 0.5 px.
_DESPECKLE: dict[str, Any] = {"ksize": 5, "threshold": 0.5}

# The fusion chooses on half-resolution copies (31 px window there, 62 px of the frames):
# ≈40 ms on 1024×436 instead of ≈300 ms, and better on the 7 MPI-Sintel pairs (fast's
# candidates: mean EPE 21.95 vs 22.57 px at full resolution).
_FUSE_LEVELS = 1

# fast's stage fuses, pixel by pixel (estimators/large.fuse), fast's own flow with
# fast's own DIS (half resolution, short descent) seeded by the large-displacement flow.
# fast runs on every pair of a video, so the stage must stay cheap on a large-motion
# clip. Measured on the cached candidates of the 7 MPI-Sintel pairs (raw DIS fast: mean
# 24.25 px): these two fused at quarter resolution (21 px window there) 22.04 px (worst
# pair 1.03× raw), at half resolution (31 px) 22.07, despeckled after 22.01–22.05 (at
# 1.1–1.6× raw DIS fast's time: not worth it for fast); adding raw DIS fast 22.08; adding
# DIS fast with its full descent at half resolution (+1.5× raw) 21.92 (1.01×); the
# previous set (those four, a full-resolution weighted-median fusion) 22.13 px at 40× raw.
_FAST_LARGE: dict[str, Any] = {
    "above": _LARGE_AT,
    "cells_above": _CELLS_AT,
    "levels": 2,
    "keep": True,
    "size": 21,
    "fuse_levels": 2,
    "candidates": ({"half_resolution": True, "seeded": True, "dis": _FAST_DIS},),
}

# balanced's stage fuses balanced's own flow with DIS medium seeded by the
# large-displacement flow (≈1× raw DIS medium more). On the cached candidates of the 7
# MPI-Sintel pairs (raw DIS medium: mean 23.19 px), fused at half resolution and
# despeckled: 21.87 px (worst pair 1.07×); adding raw DIS medium 21.96 (1.06×); the
# previous set (raw, seeded, seeded refined by balanced's stages, weighted median;
# 10× raw DIS medium) 22.75 px.
_BALANCED_DIS = {
    "preset": "medium",
    "finest_scale": 0,
    "coarsest_scale": 0,
    "patch_size": 6,
    "patch_stride": 4,
    "descent_iterations": 3,
    "refine_iterations": 0,
}
_SEEDED_MEDIUM_LARGE: dict[str, Any] = {
    "above": _LARGE_AT,
    "cells_above": _CELLS_AT,
    "levels": 2,
    "keep": True,
    "size": 31,
    "fuse_levels": _FUSE_LEVELS,
    "despeckle": _DESPECKLE,
    "candidates": ({"seeded": True, "dis": {"preset": "medium"}},),
}

_FAST: dict[str, Any] = {
    "half_resolution": True,
    "estimator": "dis",
    "dis": _FAST_DIS,
    "large": _FAST_LARGE,
    "small": _SMALL,
}

# Chosen by bench/tune_presets.py (see bench/results/ and the module docstring). Numbers:
# mean EPE on the 8 Middlebury pairs; time as a multiple of the raw baseline, same run.
PRESETS: dict[str, Preset] = {
    "fast": Preset(
        "DIS on a Gaussian half-resolution copy, one descent step, no refinement",
        _FAST,
    ),
    # 0.375 px at ≈1.4× raw DIS medium: fast's flow, then DIS on the full-resolution level
    # alone (coarsest_scale=0) starting from it, with small sparse patches and short
    # descents, then one variational refinement step at half resolution. The coarse levels
    # come from fast's anti-aliased half-resolution copy instead of DIS's box-filtered
    # pyramid. Against the previous balanced (DIS's own pyramid, 0.442 px): Urban3's
    # repetitive facade 1.51 → 0.94 px, Urban2 +0.024 px, Venus +0.007, Dimetrodon +0.004,
    # the rest within 0.002; under an illumination ramp 0.393 vs 0.467 px; the synthetic
    # suite 0.046 vs 0.044 px. Seeding a full DIS pyramid instead left Urban3 at 1.49 px;
    # a Gaussian pre-filter of the frames reached 0.379 px but lost on 7 of 8 sequences.
    "balanced": Preset(
        "fast, then DIS on the full-resolution level from there, refined at half resolution",
        {
            "initial": {k: v for k, v in _FAST.items() if k not in ("small", "large")},
            "estimator": "dis",
            "dis": {
                "preset": "medium",
                "finest_scale": 0,
                "coarsest_scale": 0,
                "patch_size": 6,
                "patch_stride": 4,
                "descent_iterations": 3,
                "refine_iterations": 0,
            },
            "refine_scale": 0.5,
            "refinement": {"iterations": 1},
            "large": _SEEDED_MEDIUM_LARGE,
            "small": _SMALL,
        },
    ),
    # 0.248 px at ≈2.0× raw DeepFlow: DeepFlow on frames enlarged 1.35× (a finer grid for
    # thin structures and sub-pixel motion), then an image-guided weighted median that
    # only replaces vectors it moves by more than 0.5 px (outliers), and in which pixels
    # the frames contradict (high-pass warping residual above 2× its median) do not
    # vote. Without that last rule 0.255 px: it gains on 6 of the 8 sequences (most on
    # Urban3, Urban2 and Grove3), Hydrangea loses 0.002 px; 1.5× to 3× the median were
    # within 0.001 px of each other; under the lighting ramp 0.264 vs 0.271 px; the
    # synthetic suite 0.025 px either way. ×1.45 reaches 0.244 px at ≈2.3×, at the edge
    # of the 2 s budget.
    "accurate": Preset(
        "DeepFlow on 1.35× enlarged frames + weighted-median outlier filter of trusted pixels",
        {
            "estimator": "deepflow",
            "upscale": 1.35,
            "median": {"radius": 9, "sigma": 10.0, "threshold": 0.5, "trust": 2.0},
            # Where DeepFlow leaves the motion unexplained: DeepFlow's own flow and
            # DIS medium seeded by the large-displacement flow, fused pixel by pixel.
            # On the cached candidates of the 7 MPI-Sintel pairs, fused at half
            # resolution and despeckled: mean 21.00 px; with raw DIS medium as a third
            # candidate 21.42 (the previous set, weighted-median filtered: 21.49).
            "large": _SEEDED_MEDIUM_LARGE,  # balanced's stage: its flow + seeded DIS medium
            "small": _SMALL,
        },
    ),
}
