"""Dense optical flow from OpenCV 5.1 (``video`` module and opencv-contrib's ``optflow``).

Each public function takes two 8-bit frames of one size (gray ``(H, W)``; BGR
``(H, W, 3)`` for :func:`rlof`) and returns the flow from ``frame0`` to ``frame1`` as
an ``(H, W, 2)`` float32 array of (dx, dy) in pixels, dx to the right and dy **down**,
so that ``frame0(x, y) ≈ frame1(x + dx, y + dy)``. Use :func:`flowdir.estimate` for
arrays of any supported dtype, paths, validation and a :class:`~flowdir.field.FlowField`.

OpenCV objects are kept per thread and per parameter set: DIS allocates its buffers
on the first call, so a reused instance is about twice as fast on the next frame.
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..motion import FlowdirError

__all__ = [
    "DIS_PRESETS",
    "deepflow",
    "dis",
    "dis_parameters",
    "farneback",
    "pcaflow",
    "rlof",
    "tvl1",
]

Flow = NDArray[np.float32]

_local = threading.local()
_CACHE_SIZE = 16


def cached(key: tuple[Any, ...], factory: Callable[[], Any]) -> Any:
    """An OpenCV object for ``key``, made once per thread (they are not thread-safe).

    The last :data:`_CACHE_SIZE` keys used are kept; a new one evicts the least
    recently used. (Clearing the whole cache instead made every method rebuild its DIS
    instance, buffers and all, after a benchmark's 16th configuration × frame size.)
    """
    cache: OrderedDict[tuple[Any, ...], Any] = _local.__dict__.setdefault("cache", OrderedDict())
    obj = cache.get(key)
    if obj is None:
        obj = factory()
        cache[key] = obj
        if len(cache) > _CACHE_SIZE:
            cache.popitem(last=False)
    else:
        cache.move_to_end(key)
    return obj


def call_opencv(method: str, fn: Callable[[], Any]) -> Any:
    """Run an OpenCV call, turning its errors into a FlowdirError naming the method."""
    try:
        return fn()
    except cv2.error as exc:
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else "error"
        raise FlowdirError(f"{method}: OpenCV rejected the input or parameters: {msg}") from None
    except MemoryError:
        raise FlowdirError(f"{method}: OpenCV ran out of memory on these frames") from None


def _flow(flow: Any) -> Flow:
    return np.asarray(flow, dtype=np.float32)


# --- DIS ------------------------------------------------------------------------

#: OpenCV's DIS presets by name.
DIS_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}

# our name -> OpenCV's setter/getter suffix
_DIS_KNOBS = {
    "finest_scale": "FinestScale",
    "coarsest_scale": "CoarsestScale",
    "patch_size": "PatchSize",
    "patch_stride": "PatchStride",
    "descent_iterations": "GradientDescentIterations",
    "refine_iterations": "VariationalRefinementIterations",
    "refine_alpha": "VariationalRefinementAlpha",
    "refine_gamma": "VariationalRefinementGamma",
    "refine_delta": "VariationalRefinementDelta",
    "mean_normalization": "UseMeanNormalization",
    "spatial_propagation": "UseSpatialPropagation",
}


def _check_preset(preset: str) -> None:
    if preset not in DIS_PRESETS:
        raise FlowdirError(
            f"dis: preset={preset!r} is not allowed; choose one of: {', '.join(DIS_PRESETS)}"
        )


@functools.cache
def _preset_values(preset: str) -> tuple[tuple[str, Any], ...]:
    obj = cv2.DISOpticalFlow_create(DIS_PRESETS[preset])
    out = []
    for ours, cv_name in _DIS_KNOBS.items():
        v = getattr(obj, "get" + cv_name)()
        out.append((ours, round(float(v), 6) if isinstance(v, float) else v))
    return tuple(out)


def dis_parameters(preset: str = "medium") -> dict[str, Any]:
    """The parameter values of an OpenCV DIS preset, under :func:`dis`'s names."""
    _check_preset(preset)
    return dict(_preset_values(preset))


def dis(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    *,
    preset: str = "medium",
    finest_scale: int | None = None,
    coarsest_scale: int | None = None,
    patch_size: int | None = None,
    patch_stride: int | None = None,
    descent_iterations: int | None = None,
    refine_iterations: int | None = None,
    refine_alpha: float | None = None,
    refine_gamma: float | None = None,
    refine_delta: float | None = None,
    mean_normalization: bool | None = None,
    spatial_propagation: bool | None = None,
    initial: Flow | None = None,
) -> Flow:
    """Dense Inverse Search flow (Kroeger et al. 2016), OpenCV's ``DISOpticalFlow``.

    Patches of ``patch_size`` px on a grid of ``patch_stride`` px are matched by inverse
    compositional gradient descent, coarse to fine, densified, and refined by a few
    variational iterations per scale. Every parameter left None keeps the preset's value.

    Parameters
    ----------
    frame0, frame1 : ndarray of uint8, shape (H, W)
        Gray frames of one size.
    preset : {"ultrafast", "fast", "medium"}
        OpenCV's starting point.
    finest_scale : int
        Finest pyramid level computed: 0 is full resolution, 2 is a quarter (the
        flow is upsampled from there). The biggest speed/accuracy knob.
    coarsest_scale : int
        Coarsest pyramid level; -1 chooses it from the image size.
    patch_size, patch_stride : int
        Patch side and grid step, px (stride < size).
    descent_iterations : int
        Gradient-descent iterations per patch.
    refine_iterations : int
        Variational refinement iterations per scale (0 disables it).
    refine_alpha, refine_gamma, refine_delta : float
        Refinement weights of smoothness, gradient constancy and colour constancy.
    mean_normalization : bool
        Subtract patch means (robust to illumination changes).
    spatial_propagation : bool
        Propagate good patch matches to neighbours.
    initial : ndarray of float32, shape (H, W, 2), optional
        A first estimate of the flow (px): every patch also tries it and keeps it where
        it matches better. With ``coarsest_scale=0`` DIS works from it on the finest
        level alone.

    Returns
    -------
    ndarray of float32, shape (H, W, 2)
        (dx, dy) in px; dy down.

    References
    ----------
    T. Kroeger, R. Timofte, D. Dai, L. Van Gool, "Fast Optical Flow using Dense
    Inverse Search", ECCV 2016.

    Examples
    --------
    >>> import numpy as np
    >>> from flowdir import evaluate
    >>> a = evaluate.texture((64, 64), seed=1).astype(np.uint8)
    >>> b = np.roll(a, 2, axis=1)
    >>> flow = dis(a, b, preset="medium")
    >>> round(float(np.median(flow[..., 0])), 1)
    2.0
    """
    _check_preset(preset)
    knobs = {
        "finest_scale": finest_scale,
        "coarsest_scale": coarsest_scale,
        "patch_size": patch_size,
        "patch_stride": patch_stride,
        "descent_iterations": descent_iterations,
        "refine_iterations": refine_iterations,
        "refine_alpha": refine_alpha,
        "refine_gamma": refine_gamma,
        "refine_delta": refine_delta,
        "mean_normalization": mean_normalization,
        "spatial_propagation": spatial_propagation,
    }
    set_knobs = tuple((k, v) for k, v in knobs.items() if v is not None)
    values = dict(_preset_values(preset)) | dict(set_knobs)
    size, stride = values["patch_size"], values["patch_stride"]
    if not 0 < stride < size:
        raise FlowdirError(f"dis: patch_stride must be > 0 and < patch_size; got {stride}, {size}")

    def make() -> Any:
        obj = cv2.DISOpticalFlow_create(DIS_PRESETS[preset])
        for k, v in set_knobs:
            getattr(obj, "set" + _DIS_KNOBS[k])(v)
        # DIS lowers its finest scale during its first call on a frame too small for
        # it, and that first call then differs from every later one; a throw-away
        # call settles it, so a result never depends on what the instance saw before.
        blank = np.zeros(frame0.shape[:2], np.uint8)
        obj.calc(blank, blank, None)
        return obj

    # One instance per frame size: the finest scale it settles on depends on the size.
    # Seeded calls get instances of their own: DIS keeps the last initial flow it was
    # given and would go on trying it in later calls without one.
    key = ("dis", preset, set_knobs, frame0.shape[:2], initial is not None)
    obj = call_opencv("dis", lambda: cached(key, make))
    if initial is None:
        # Never pass an output array: DIS would take it as the initial flow.
        return _flow(call_opencv("dis", lambda: obj.calc(frame0, frame1, None)))
    if np.shape(initial) != (*frame0.shape[:2], 2):
        raise FlowdirError(
            f"dis: initial flow must have shape {(*frame0.shape[:2], 2)}; got {np.shape(initial)}"
        )
    # DIS writes its result into the array it reads the estimate from: give it a copy.
    init = np.asarray(initial, dtype=np.float32)
    if init.flags.c_contiguous:
        guess = init.copy()
    else:
        # e.g. refine.halved's view of a (2, H, W) buffer: cv2.merge interleaves the two
        # planes in one pass (numpy's transposing copy took 4× as long at 640×480)
        guess = cv2.merge((np.ascontiguousarray(init[..., 0]), np.ascontiguousarray(init[..., 1])))
    return _flow(call_opencv("dis", lambda: obj.calc(frame0, frame1, guess)))


# --- Farnebäck --------------------------------------------------------------------


def farneback(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    *,
    pyr_scale: float = 0.5,
    levels: int = 3,
    winsize: int = 15,
    iterations: int = 3,
    poly_n: int = 5,
    poly_sigma: float = 1.2,
    gaussian: bool = False,
) -> Flow:
    """Farnebäck's polynomial-expansion flow, ``cv2.calcOpticalFlowFarneback``.

    Parameters
    ----------
    frame0, frame1 : ndarray of uint8, shape (H, W)
    pyr_scale : float
        Scale between pyramid levels (< 1).
    levels : int
        Pyramid levels including the full image.
    winsize : int
        Averaging window, px: larger is smoother and more robust.
    iterations : int
        Iterations per level.
    poly_n, poly_sigma : int, float
        Neighbourhood (px) and Gaussian σ of the polynomial fit (5, 1.1 or 7, 1.5).
    gaussian : bool
        Gaussian instead of box averaging window.

    Returns
    -------
    ndarray of float32, shape (H, W, 2)

    References
    ----------
    G. Farnebäck, "Two-Frame Motion Estimation Based on Polynomial Expansion", SCIA 2003.
    """
    if not 0 < pyr_scale < 1:
        raise FlowdirError(f"farneback: pyr_scale must be in (0, 1); got {pyr_scale}")
    flags = cv2.OPTFLOW_FARNEBACK_GAUSSIAN if gaussian else 0
    return _flow(
        call_opencv(
            "farneback",
            lambda: cv2.calcOpticalFlowFarneback(
                frame0,
                frame1,
                None,
                pyr_scale,
                levels,
                winsize,
                iterations,
                poly_n,
                poly_sigma,
                flags,
            ),
        )
    )


# --- contrib: TV-L1, DeepFlow, PCAFlow, RLOF -------------------------------------------


def tvl1(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    *,
    tau: float = 0.25,
    lambda_: float = 0.15,
    theta: float = 0.3,
    scales: int = 5,
    warps: int = 5,
    epsilon: float = 0.01,
    inner_iterations: int = 30,
    outer_iterations: int = 10,
    scale_step: float = 0.8,
    gamma: float = 0.0,
    median_filtering: int = 5,
) -> Flow:
    """Dual TV-L1 flow (Zach, Pock, Bischof 2007), ``cv2.optflow.DualTVL1OpticalFlow``.

    Parameters
    ----------
    frame0, frame1 : ndarray of uint8, shape (H, W)
    tau : float
        Time step of the numerical scheme.
    lambda_ : float
        Data-term weight: smaller is smoother.
    theta : float
        Tightness of the coupling between the two sub-problems.
    scales, scale_step : int, float
        Pyramid levels and the scale between them.
    warps : int
        Warps per level.
    epsilon : float
        Stopping threshold.
    inner_iterations, outer_iterations : int
        Iterations of the inner and outer loops.
    gamma : float
        Illumination-change term weight (0 disables it).
    median_filtering : int
        Median filter size applied to the flow between warps (1 disables it).

    Returns
    -------
    ndarray of float32, shape (H, W, 2)

    References
    ----------
    C. Zach, T. Pock, H. Bischof, "A Duality Based Approach for Realtime TV-L1
    Optical Flow", DAGM 2007.
    """
    args = (tau, lambda_, theta, scales, warps, epsilon, inner_iterations,
            outer_iterations, scale_step, gamma, median_filtering)  # fmt: skip
    obj = call_opencv(
        "tvl1",
        lambda: cached(("tvl1", *args), lambda: cv2.optflow.DualTVL1OpticalFlow_create(*args)),
    )
    return _flow(call_opencv("tvl1", lambda: obj.calc(frame0, frame1, None)))


def deepflow(frame0: NDArray[np.uint8], frame1: NDArray[np.uint8]) -> Flow:
    """DeepFlow's variational flow (Weinzaepfel et al. 2013), opencv-contrib.

    OpenCV's DeepFlow is the variational part of the method (colour and gradient
    constancy, robust smoothness, coarse-to-fine warping) without DeepMatching; its
    Python binding exposes no parameters.

    Parameters
    ----------
    frame0, frame1 : ndarray of uint8, shape (H, W)

    Returns
    -------
    ndarray of float32, shape (H, W, 2)

    References
    ----------
    P. Weinzaepfel, J. Revaud, Z. Harchaoui, C. Schmid, "DeepFlow: Large displacement
    optical flow with deep matching", ICCV 2013.
    """
    obj = cached(("deepflow",), cv2.optflow.createOptFlow_DeepFlow)
    return _flow(call_opencv("deepflow", lambda: obj.calc(frame0, frame1, None)))


def pcaflow(frame0: NDArray[np.uint8], frame1: NDArray[np.uint8]) -> Flow:
    """PCA-Flow (Wulff & Black 2015): sparse matches fitted by a PCA flow basis, opencv-contrib.

    OpenCV's defaults (basis 18×14, sparse rate 0.024, ...); the Python constructor that
    takes parameters crashes OpenCV 5.1, so none are exposed. Needs frames of at least
    64 px a side (smaller ones crash OpenCV as well).

    Parameters
    ----------
    frame0, frame1 : ndarray of uint8, shape (H, W)

    Returns
    -------
    ndarray of float32, shape (H, W, 2)

    References
    ----------
    J. Wulff, M. J. Black, "Efficient Sparse-to-Dense Optical Flow Estimation using a
    Learned Basis and Layers", CVPR 2015.
    """
    obj = cached(("pcaflow",), cv2.optflow.createOptFlow_PCAFlow)
    return _flow(call_opencv("pcaflow", lambda: obj.calc(frame0, frame1, None)))


_RLOF_INTERPOLATION = {
    "geodesic": cv2.optflow.INTERP_GEO,
    "epic": cv2.optflow.INTERP_EPIC,
    "ric": cv2.optflow.INTERP_RIC,
}


def rlof(
    frame0: NDArray[np.uint8],
    frame1: NDArray[np.uint8],
    *,
    grid_step: int = 6,
    forward_backward_threshold: float = 1.0,
    interpolation: str = "epic",
    post_processing: bool = True,
    variational_refinement: bool = False,
) -> Flow:
    """Dense Robust Local Optical Flow (Senst et al.), ``cv2.optflow.calcOpticalFlowDenseRLOF``.

    Robust local flow on a grid of seeds, filtered by a forward–backward check and
    interpolated edge-aware to every pixel.

    Parameters
    ----------
    frame0, frame1 : ndarray of uint8, shape (H, W, 3)
        BGR frames (the default cross-based support region needs colour).
    grid_step : int
        Seed grid step, px.
    forward_backward_threshold : float
        Seeds whose forward–backward error exceeds this (px) are dropped; ≤ 0 disables it.
    interpolation : {"epic", "geodesic", "ric"}
        Sparse-to-dense interpolation.
    post_processing : bool
        Fast global smoother on the result.
    variational_refinement : bool
        Variational refinement of the interpolated flow.

    Returns
    -------
    ndarray of float32, shape (H, W, 2)

    References
    ----------
    T. Senst, V. Eiselein, T. Sikora, "Robust Local Optical Flow for Feature
    Tracking", IEEE TCSVT 2012; T. Geistert, T. Senst, T. Sikora, "Robust local
    optical flow: dense motion vector field interpolation", PCS 2016.
    """
    if interpolation not in _RLOF_INTERPOLATION:
        raise FlowdirError(
            f"rlof: interpolation={interpolation!r} is not allowed; choose one of: "
            f"{', '.join(_RLOF_INTERPOLATION)}"
        )
    if grid_step < 1:
        raise FlowdirError(f"rlof: grid_step must be ≥ 1 px; got {grid_step}")
    return _flow(
        call_opencv(
            "rlof",
            lambda: cv2.optflow.calcOpticalFlowDenseRLOF(
                frame0,
                frame1,
                None,
                forwardBackwardThreshold=forward_backward_threshold,
                gridStep=(grid_step, grid_step),
                interp_type=_RLOF_INTERPOLATION[interpolation],
                use_post_proc=post_processing,
                use_variational_refinement=variational_refinement,
            ),
        )
    )
