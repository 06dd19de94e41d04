"""Frames in, 8-bit frames out: reading, checking and converting the estimators' input.

Every estimator sees two 8-bit frames of one size: gray ``(H, W)`` or BGR ``(H, W, 3)``.
Conversion keeps brightness constancy: both frames of a pair go through the *same*
affine map to 0..255, so a pixel that keeps its value in the input keeps it here.
"""

from __future__ import annotations

import os
import threading
import weakref
from collections import OrderedDict
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..motion import FlowdirError

#: The smallest frame (either side, px) any estimator accepts: below it OpenCV's
#: pyramids have no level left to work on.
MIN_SIDE = 16

_DTYPES = "uint8, uint16 or float (float16/32/64)"

#: Read-only frames whose :func:`pyr_down` is kept (a video frame is the second frame
#: of one pair and the first of the next, solved in two worker threads).
PYR_CACHE = 6
_pyr_lock = threading.Lock()
_pyr: OrderedDict[int, tuple[weakref.ref, NDArray[np.uint8]]] = OrderedDict()


def pyr_down(img: NDArray) -> NDArray:
    """``cv2.pyrDown(img)``, computed once per read-only frame.

    The video sources hand on their frames read-only (``flags.writeable`` False):
    the half-resolution copy of such a frame is kept (the last :data:`PYR_CACHE`, held
    by a weak reference to the frame, so an id reused by a new array never matches)
    and given again, read-only, to the pair that shares the frame. A writeable
    array may change between calls, so it is always reduced afresh.
    """
    if img.flags.writeable:
        return cv2.pyrDown(img)
    key = id(img)
    with _pyr_lock:
        hit = _pyr.get(key)
        if hit is not None and hit[0]() is img:
            _pyr.move_to_end(key)
            return hit[1]
    small = cv2.pyrDown(img)
    small.flags.writeable = False
    with _pyr_lock:
        _pyr[key] = (weakref.ref(img), small)
        _pyr.move_to_end(key)
        while len(_pyr) > PYR_CACHE:
            _pyr.popitem(last=False)
    return small


def read_frame(name: str, frame: Any) -> NDArray:
    """``frame`` as an array: arrays pass through, paths are read with OpenCV.

    Colour images are in OpenCV's BGR order (as ``cv2.imread`` gives them).
    """
    if isinstance(frame, str | os.PathLike):
        path = Path(frame)
        if not path.is_file():
            raise FlowdirError(f"{name}: cannot read {str(path)!r}: no such file")
        # imdecode instead of imread: imread warns on stderr and cannot read non-ASCII paths.
        try:
            data = np.fromfile(path, dtype=np.uint8)
        except OSError as exc:
            raise FlowdirError(f"{name}: cannot read {str(path)!r}: {exc.strerror}") from None
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
        if img is None:
            raise FlowdirError(f"{name}: {str(path)!r} is not an image OpenCV can decode")
        return img
    if isinstance(frame, np.ndarray):
        return frame
    if isinstance(frame, list | tuple):
        return np.asarray(frame)
    raise FlowdirError(f"{name}: expected an image array or a path; got {type(frame).__name__}")


def check_frame(name: str, img: NDArray) -> NDArray:
    """Raise FlowdirError naming ``name`` unless ``img`` is a usable image."""
    if img.size == 0:
        raise FlowdirError(f"{name}: the image is empty (shape {img.shape})")
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (1, 3, 4)):
        raise FlowdirError(
            f"{name}: expected a gray (H, W) or colour (H, W, 1|3|4) image; got shape {img.shape}"
        )
    if not (img.dtype in (np.uint8, np.uint16) or np.issubdtype(img.dtype, np.floating)):
        raise FlowdirError(f"{name}: dtype {img.dtype} is not supported; use {_DTYPES}")
    if img.dtype.kind == "f" and not np.isfinite(img).all():
        raise FlowdirError(f"{name}: the image has NaN or infinite values")
    h, w = img.shape[:2]
    if min(h, w) < MIN_SIDE:
        raise FlowdirError(
            f"{name}: the image is {w}×{h} px; flow needs at least {MIN_SIDE} px a side"
        )
    return img


def _to_uint8(a: NDArray, b: NDArray) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    if a.dtype == np.uint8 and b.dtype == np.uint8:
        return a, b
    # One affine map for both frames: brightness constancy survives the conversion.
    lo = min(float(a.min()), float(b.min()))
    hi = max(float(a.max()), float(b.max()))
    scale = 255.0 / (hi - lo) if hi > lo else 0.0

    def conv(x: NDArray) -> NDArray[np.uint8]:
        y = (x.astype(np.float32) - np.float32(lo)) * np.float32(scale)
        return np.clip(np.rint(y), 0, 255).astype(np.uint8)

    return conv(a), conv(b)


def _channels(img: NDArray, color: bool) -> NDArray[np.uint8]:
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    if color:
        if img.ndim == 2:
            return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        return img if img.shape[2] == 3 else cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if img.ndim == 2:
        return img
    code = cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
    return cv2.cvtColor(img, code)


def prepare_pair(
    frame0: Any, frame1: Any, *, color: bool = False, min_side: int = MIN_SIDE
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """Two frames (arrays or paths) as contiguous 8-bit gray (or BGR with ``color``) images.

    Raises
    ------
    FlowdirError
        Naming ``frame0``/``frame1`` for an unreadable path, an empty image, a bad
        shape or dtype, or frames of different sizes.
    """
    a = check_frame("frame0", read_frame("frame0", frame0))
    b = check_frame("frame1", read_frame("frame1", frame1))
    if a.shape[:2] != b.shape[:2]:
        raise FlowdirError(
            f"frame1: size {b.shape[1]}×{b.shape[0]} px differs from frame0's "
            f"{a.shape[1]}×{a.shape[0]} px"
        )
    h, w = a.shape[:2]
    if min(h, w) < min_side:
        raise FlowdirError(
            f"frame0: the image is {w}×{h} px; this method needs at least {min_side} px a side"
        )
    a, b = _to_uint8(a, b)
    return (
        np.ascontiguousarray(_channels(a, color)),
        np.ascontiguousarray(_channels(b, color)),
    )
