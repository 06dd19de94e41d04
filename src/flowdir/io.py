"""Reading and writing flow fields: Middlebury ``.flo``, KITTI 16-bit PNG and ``.npy``.

The format follows the file extension. All three hold (dx, dy) in pixels, dx right
and dy **down** (image axes), from the first frame to the second. None of them
stores ``dt``: pass it to :func:`read_flow` when you know it.

* ``.flo`` (Middlebury, Baker et al. 2011): float32 tag 202021.25, int32 width,
  int32 height, then height×width (u, v) float32 pairs, row-major, little-endian.
  Components with |value| > 1e9 mean "unknown": such pixels read as invalid (with
  dx = dy = 0) and invalid pixels are written as 1e10.
* ``.png`` (KITTI 2012/2015): 16-bit, 3 channels R = u, G = v, B = valid, with
  u = (R − 2¹⁵)/64 px; so |dx|, |dy| < 512 px at 1/64 px resolution.
* ``.npy``: an (H, W, 2) float32 array; invalid pixels are NaN.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import cv2
import numpy as np

from .field import FlowField
from .motion import FlowdirError

__all__ = ["FLO_TAG", "FORMATS", "read_flow", "write_flow", "write_mask"]

#: The Middlebury ``.flo`` magic number ("PIEH" read as a float32).
FLO_TAG = np.float32(202021.25)
#: |component| above this marks an unknown flow in ``.flo`` files.
FLO_UNKNOWN_THRESHOLD = 1e9
_FLO_UNKNOWN = np.float32(1e10)
_KITTI_OFFSET = 2.0**15
_KITTI_SCALE = 64.0
_MAX_SIDE = 1 << 16

#: Extension -> format name.
FORMATS = {".flo": "Middlebury .flo", ".png": "KITTI 16-bit PNG", ".npy": "NumPy .npy"}


def _format(path: Path) -> str:
    ext = path.suffix.lower()
    if ext not in FORMATS:
        allowed = ", ".join(f"{k} ({v})" for k, v in FORMATS.items())
        raise FlowdirError(
            f"{path}: unknown flow format {ext or '(no extension)'!r}; use {allowed}"
        )
    return ext


def read_flow(path: str | os.PathLike[str], *, dt: float | None = None) -> FlowField:
    """Read a flow field, the format chosen by the extension (.flo, .png, .npy).

    Parameters
    ----------
    path : str or path-like
    dt : float, optional
        Seconds between the two frames, stored in the returned field.

    Returns
    -------
    FlowField
        ``valid`` marks the known pixels (None when every pixel is known).

    Raises
    ------
    FlowdirError
        Naming the file: missing, wrong format, bad header, truncated data.
    """
    p = Path(path)
    ext = _format(p)
    if not p.is_file():
        raise FlowdirError(f"{p}: no such file")
    reader = {".flo": _read_flo, ".png": _read_kitti, ".npy": _read_npy}[ext]
    dx, dy, valid = reader(p)
    if valid is not None and valid.all():
        valid = None
    return FlowField(dx, dy, dt=dt, valid=valid, method=f"file:{p.name}")


def write_flow(path: str | os.PathLike[str], field: FlowField, *, unknown: bool = True) -> Path:
    """Write ``field`` in the format its extension names (.flo, .png, .npy).

    Parameters
    ----------
    path : str or path-like
    field : FlowField
    unknown : bool
        Write invalid pixels (``field.valid`` False) as unknown (1e10 in ``.flo``,
        valid = 0 in KITTI PNG, NaN in ``.npy``). With False every pixel's vector is
        written (a dense field); keep the mask apart with :func:`write_mask`.

    Returns
    -------
    Path

    Raises
    ------
    FlowdirError
        For an unknown extension, flow a KITTI PNG cannot hold (|d| ≥ 512 px) or a
        file that cannot be written.
    """
    p = Path(path)
    ext = _format(p)
    if not isinstance(field, FlowField):
        raise FlowdirError(f"{p}: write_flow needs a FlowField; got {type(field).__name__}")
    if not unknown and field.valid is not None:
        field = dataclasses.replace(field, valid=None)
    writer = {".flo": _write_flo, ".png": _write_kitti, ".npy": _write_npy}[ext]
    try:
        writer(p, field)
    except OSError as exc:
        raise FlowdirError(f"{p}: cannot write ({exc.strerror or exc})") from None
    return p


def write_mask(path: str | os.PathLike[str], field: FlowField) -> Path:
    """Write ``field``'s trust mask as an 8-bit gray PNG: 255 trusted, 0 not.

    Pixels are trusted where ``field.valid`` is True (every pixel when it is None), e.g.
    those passing the forward–backward check of ``estimate(..., consistency=True)``.

    Raises
    ------
    FlowdirError
        When ``path`` does not end in ``.png`` or cannot be written.
    """
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise FlowdirError(f"{p}: a mask is written as PNG; use a .png name")
    ok, buf = cv2.imencode(".png", np.where(field.mask, 255, 0).astype(np.uint8))
    if not ok:
        raise FlowdirError(f"{p}: OpenCV could not encode the PNG")
    try:
        buf.tofile(p)
    except OSError as exc:
        raise FlowdirError(f"{p}: cannot write ({exc.strerror or exc})") from None
    return p


# --- .flo -----------------------------------------------------------------------------


def _read_flo(p: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    raw = p.read_bytes()
    if len(raw) < 12:
        raise FlowdirError(f"{p}: not a .flo file (only {len(raw)} bytes, the header has 12)")
    tag = np.frombuffer(raw, "<f4", 1, 0)[0]
    if tag != FLO_TAG:
        raise FlowdirError(f"{p}: not a .flo file (tag {tag!r}, expected {float(FLO_TAG)})")
    w, h = (int(v) for v in np.frombuffer(raw, "<i4", 2, 4))
    if not (0 < w < _MAX_SIDE and 0 < h < _MAX_SIDE):
        raise FlowdirError(f"{p}: bad .flo header: width {w}, height {h}")
    need = 12 + 8 * w * h
    if len(raw) != need:
        what = "truncated" if len(raw) < need else "has trailing data"
        raise FlowdirError(
            f"{p}: .flo data {what}: {w}×{h} needs {need} bytes, the file has {len(raw)}"
        )
    data = np.frombuffer(raw, "<f4", 2 * w * h, 12).reshape(h, w, 2).astype(np.float32)
    known = np.isfinite(data).all(axis=2) & (np.abs(data) <= FLO_UNKNOWN_THRESHOLD).all(axis=2)
    data[~known] = 0
    return data[..., 0], data[..., 1], known


def _write_flo(p: Path, field: FlowField) -> None:
    h, w = field.shape
    data = np.empty((h, w, 2), "<f4")
    data[..., 0] = field.dx
    data[..., 1] = field.dy
    if field.valid is not None:
        data[~field.valid] = _FLO_UNKNOWN
    with open(p, "wb") as f:
        f.write(np.asarray(FLO_TAG, "<f4").tobytes())
        f.write(np.array([w, h], "<i4").tobytes())
        f.write(data.tobytes())


# --- KITTI PNG ----------------------------------------------------------------------------


def _read_kitti(p: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    img = cv2.imdecode(np.fromfile(p, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FlowdirError(f"{p}: not a PNG image OpenCV can decode")
    if img.dtype != np.uint16 or img.ndim != 3 or img.shape[2] != 3:
        raise FlowdirError(
            f"{p}: not a KITTI flow PNG (needs 16-bit, 3 channels; got {img.dtype}, "
            f"shape {img.shape})"
        )
    # OpenCV gives BGR: B = valid, G = v, R = u.
    valid = img[..., 0] > 0
    dx = (img[..., 2].astype(np.float32) - _KITTI_OFFSET) / _KITTI_SCALE
    dy = (img[..., 1].astype(np.float32) - _KITTI_OFFSET) / _KITTI_SCALE
    dx[~valid] = 0
    dy[~valid] = 0
    return dx, dy, valid


def _write_kitti(p: Path, field: FlowField) -> None:
    valid = field.mask
    enc = []
    for name, comp in (("dx", field.dx), ("dy", field.dy)):
        v = np.rint(comp.astype(np.float64) * _KITTI_SCALE + _KITTI_OFFSET)
        bad = valid & ((v < 0) | (v > 65535))
        if bad.any():
            y, x = np.argwhere(bad)[0]
            raise FlowdirError(
                f"{p}: {name} = {comp[y, x]:g} px at (x={x}, y={y}) does not fit a KITTI PNG "
                "(|dx|, |dy| < 512 px)"
            )
        v[~valid] = 0
        enc.append(v.astype(np.uint16))
    img = np.dstack([valid.astype(np.uint16), enc[1], enc[0]])  # BGR
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise FlowdirError(f"{p}: OpenCV could not encode the PNG")
    buf.tofile(p)


# --- .npy ----------------------------------------------------------------------------------


def _read_npy(p: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    try:
        arr = np.load(p, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise FlowdirError(f"{p}: not a readable .npy file ({exc})") from None
    if arr.ndim != 3 or arr.shape[2] != 2 or not np.issubdtype(arr.dtype, np.floating):
        raise FlowdirError(
            f"{p}: a flow .npy holds an (H, W, 2) float array; got {arr.dtype} {arr.shape}"
        )
    arr = arr.astype(np.float32)
    known = np.isfinite(arr).all(axis=2)
    arr[~known] = 0
    return arr[..., 0], arr[..., 1], known


def _write_npy(p: Path, field: FlowField) -> None:
    arr = field.to_array().astype(np.float32)
    if field.valid is not None:
        arr[~field.valid] = np.nan
    with open(p, "wb") as f:
        np.save(f, arr, allow_pickle=False)
