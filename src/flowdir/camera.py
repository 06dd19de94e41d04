"""Camera motion: the background's global image motion between two frames.

Everything about the camera lives here: the model (:class:`CameraMotion`, a 3×3
frame-0 → frame-1 pixel map), its RANSAC fit to a flow (:func:`_fit_camera`, affine
or homography), its classification (:func:`camera_components`,
:func:`classify_camera`: still, pan, forward, backward, rotation, complex), the
estimates on the frames themselves (a still camera's affine sway, a global
translation, a focus of expansion) and the per-pair decision of which motion is the
background's (:func:`_decide`, what :func:`flowdir.moving.scene_motion` reports).

Units: displacements in px per pair (full resolution unless said to be in cells of
the evidence grid), image axes (x right, y **down**); angles through
:mod:`flowdir.motion`. :mod:`flowdir.field` and :mod:`flowdir.moving` import from
here (and re-export the public names); this module imports neither.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from . import motion
from ._cells import FlowGrid, _base, _dot, _mean32, _median, _trimmed_sigma

__all__ = ["CAMERA_STILL_PX", "CameraMotion", "camera_components", "classify_camera"]


@dataclass(frozen=True)
class CameraMotion:
    """Global image motion fitted to the flow (RANSAC): what the camera did to the scene.

    ``dx``, ``dy`` are the global motion of the image content at the frame centre
    (px, image axes): a camera panning right makes the scene move left (dx < 0).

    Attributes
    ----------
    model : "affine" or "homography"
    matrix : 3×3 list mapping frame-0 pixel (x, y, 1) to frame 1.
    dx, dy : background displacement at the frame centre, px.
    speed : its speed (px/s, or px/frame without dt).
    direction : its direction under the statistics' reference; NaN when still.
    rotation : rotation of the image content, counter-clockwise on screen, in ``units``.
    scale : zoom factor (> 1: the scene grows, the camera moved closer or zoomed in).
    inlier_fraction : share of sampled pixels that follow the global motion.
    kind : what the camera did (:func:`classify_camera`): "still" (a fixed camera,
        at most a small sway), "pan" (translation dominant), "forward" / "backward"
        (expansion / contraction about a focus: a camera moving along its axis or
        zooming), "rotation", "complex"; "" when not classified.
    ambiguous : the still/moving split or the model was unclear (see
        :func:`flowdir.moving.scene_motion`); the kind is the better guess.
    background_share : share of textured cells that follow this motion (the
        background's), NaN when unknown.
    """

    model: str
    matrix: list[list[float]]
    dx: float
    dy: float
    speed: float
    direction: float
    rotation: float
    scale: float
    inlier_fraction: float
    kind: str = ""
    ambiguous: bool = False
    background_share: float = math.nan

    def flow(
        self, shape: tuple[int, int], step: int = 1
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """The displacement the global motion alone gives each pixel of a ``shape`` grid.

        With ``step`` k the grid samples every k-th pixel: cell (i, j) is pixel (k·j, k·i).
        """
        m = np.asarray(self.matrix)
        parts = self._affine_parts(shape, step)
        if parts is not None:
            return parts[0] + parts[1], parts[2] + parts[3]
        xs, ys = _grid(shape, step)
        px = m[0, 0] * xs + m[0, 1] * ys + m[0, 2]
        py = m[1, 0] * xs + m[1, 1] * ys + m[1, 2]
        if self.model == "homography":
            pw = m[2, 0] * xs + m[2, 1] * ys + m[2, 2]
            px, py = px / pw, py / pw
        return (px - xs).astype(np.float32), (py - ys).astype(np.float32)

    def _affine_parts(self, shape: tuple[int, int], step: int = 1) -> tuple[NDArray, ...] | None:
        """An affine model's :meth:`flow` as broadcast sums of a row and a column
        (float32): (x row, x column, y row, y column), or None for a homography."""
        m = np.asarray(self.matrix)
        if self.model == "homography" and not (m[2, 0] == 0 and m[2, 1] == 0 and m[2, 2] == 1):
            return None
        # affine: (A − I)·x + t
        h, w = shape
        x = (np.arange(w, dtype=np.float64) * step)[None, :]
        y = (np.arange(h, dtype=np.float64) * step)[:, None]
        return (
            ((m[0, 0] - 1) * x).astype(np.float32),
            (m[0, 1] * y + m[0, 2]).astype(np.float32),
            (m[1, 0] * x).astype(np.float32),
            ((m[1, 1] - 1) * y + m[1, 2]).astype(np.float32),
        )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()
        }


@functools.lru_cache(maxsize=16)
def _sample_grid(h: int, w: int, step: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Rows and columns of cells (step//2 + step·i, step//2 + step·j), read-only."""
    ys, xs = np.mgrid[step // 2 : h : step, step // 2 : w : step]
    ys.flags.writeable = xs.flags.writeable = False
    return ys, xs


@functools.lru_cache(maxsize=16)
def _grid(shape: tuple[int, int], step: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    h, w = shape
    xs, ys = np.meshgrid(
        np.arange(w, dtype=np.float64) * step, np.arange(h, dtype=np.float64) * step
    )
    xs.flags.writeable = ys.flags.writeable = False
    return xs, ys


#: Image motion (px per pair at the frame's half-diagonal) below which a camera
#: component (translation, expansion, rotation) counts as absent.
CAMERA_STILL_PX = 1.0


def camera_components(matrix: Any, shape: tuple[int, int]) -> tuple[float, float, float, float]:
    """Displacements (px) the global motion ``matrix`` (3×3, frame-0 → frame-1 pixels)
    gives a frame of ``shape`` (H, W): (translation at the centre, expansion and
    rotation at the half-diagonal radius, the rest of the linear part there).

    Expansion is signed (> 0: the scene grows about the centre). The linear part
    ``A − I`` splits into isotropic scale (trace/2), rotation (antisymmetric part)
    and shear (the traceless symmetric rest).
    """
    m = np.asarray(matrix, np.float64)
    h, w = shape
    c = np.array([(w - 1) / 2, (h - 1) / 2, 1.0])
    pc = m @ c
    pc = pc[:2] / pc[2]
    t = float(math.hypot(pc[0] - c[0], pc[1] - c[1]))
    r = math.hypot(w, h) / 2
    a = m[:2, :2] / (m[2, 2] if m[2, 2] else 1.0) - np.eye(2)
    exp = 0.5 * (a[0, 0] + a[1, 1])
    rot = 0.5 * (a[1, 0] - a[0, 1])
    shear = math.hypot(0.5 * (a[0, 0] - a[1, 1]), 0.5 * (a[0, 1] + a[1, 0]))
    persp = math.hypot(m[2, 0], m[2, 1]) * r * r if m[2, 2] else 0.0
    return t, float(exp * r), float(abs(rot) * r), float(shear * r + persp)


def classify_camera(
    matrix: Any, shape: tuple[int, int], *, still_px: float = CAMERA_STILL_PX
) -> str:
    """The kind of a global motion: "still", "pan", "forward", "backward",
    "rotation" or "complex".

    Each component's displacement (:func:`camera_components`) is compared; the
    largest names the kind when it reaches ``still_px`` and is at least 1.5 × every
    other (else "complex"). An expansion of 2 % per pair on a 640 × 480 frame is
    8 px at the corners: "forward", however small the translation at the centre.
    """
    t, e, r, rest = camera_components(matrix, shape)
    parts = {"pan": t, "expansion": abs(e), "rotation": r, "complex": rest}
    name, big = max(parts.items(), key=lambda kv: kv[1])
    if big < still_px:
        return "still"
    if any(v * 1.5 > big for k, v in parts.items() if k != name) or name == "complex":
        # a pan seen through a slight zoom stays a pan when the translation leads
        return "complex"
    if name == "expansion":
        return "forward" if e > 0 else "backward"
    return name


def _fit_camera(
    dx: NDArray[np.float32],
    dy: NDArray[np.float32],
    mask: NDArray[np.bool_] | None,
    model: str,
    threshold: float,
    reference: str,
    units: str,
    dt: float | None,
    pixel_step: int,
    full_shape: tuple[int, int],
    scale: np.float32 | None = None,
) -> CameraMotion | None:
    """RANSAC fit of the global motion; (dx, dy) sample every ``pixel_step``-th pixel
    (times ``scale`` where given: only the cells the fit reads are scaled)."""
    h, w = dx.shape
    step = max(1, int(math.sqrt(h * w / 800)))  # ~800 samples: plenty for 6–8 parameters
    sl = (slice(step // 2, h, step), slice(step // 2, w, step))
    ys, xs = _sample_grid(h, w, step)
    if mask is not None:  # the same cells, in the same order, as mask[ys, xs]
        keep = mask[sl]
        ys, xs = ys[keep], xs[keep]
        gx, gy = dx[sl][keep], dy[sl][keep]
    else:
        ys, xs, gx, gy = ys.ravel(), xs.ravel(), dx[sl].ravel(), dy[sl].ravel()
    if scale is not None:
        gx, gy = gx * scale, gy * scale
    if xs.size < 12:
        return None
    src = np.stack([xs, ys], 1).astype(np.float32) * pixel_step
    dst = src + np.stack([gx, gy], 1)
    cv2.setRNGSeed(1234)  # RANSAC: the same field gives the same answer
    if model == "affine":
        m, inl = cv2.estimateAffine2D(
            src,
            dst,
            method=cv2.RANSAC,
            ransacReprojThreshold=threshold,
            maxIters=1000,
            confidence=0.99,
        )
        if m is None:
            return None
        m = np.vstack([m, [0.0, 0.0, 1.0]])
    else:
        m, inl = cv2.findHomography(src, dst, cv2.RANSAC, threshold, maxIters=1000, confidence=0.99)
        if m is None:
            return None
        m = m / m[2, 2]
    fh, fw = full_shape
    c = np.array([(fw - 1) / 2, (fh - 1) / 2, 1.0])
    pc = m @ c
    cdx, cdy = pc[0] / pc[2] - c[0], pc[1] / pc[2] - c[1]
    # (Python floats: motion's one-vector path, the same float64 operations)
    cdx, cdy = float(cdx), float(cdy)
    spd, ang, _ = motion.polar(
        cdx, cdy, dt=dt, reference=reference, units=units, noise_floor=threshold
    )
    rot = float(motion.direction(float(m[0, 0]), float(m[1, 0]), units=units))
    return CameraMotion(
        model=model,
        matrix=m.tolist(),
        dx=float(cdx),
        dy=float(cdy),
        speed=float(spd),
        direction=float(ang),
        rotation=rot,
        scale=float(math.sqrt(abs(np.linalg.det(m[:2, :2])))),
        inlier_fraction=float(inl.mean()) if inl is not None and inl.size else 0.0,
        kind=classify_camera(m, full_shape),
    )


# --- estimates on the frames (cells of the evidence grid) ---


def _translation(
    f0: NDArray[np.float32], f1: NDArray[np.float32], grid: FlowGrid
) -> tuple[np.float32, np.float32]:
    """The global translation (cells) frame0 → frame1: the median flow on textured cells,
    refined by two robust Gauss–Newton steps on the frames themselves.

    The plain median of a DIS flow over a flat car park was off by 0.3 px, enough for
    every high-contrast static edge to "move" under a camera that sways 0.5 px a pair.
    """
    # Every second cell each way (inside a 2-cell margin) is plenty for two unknowns.
    k = 3
    inner = (slice(2, -2, k), slice(2, -2, k))
    a = (f0[2:-2, 3:-1][::k, ::k] - f0[2:-2, 1:-3][::k, ::k]) * np.float32(0.5)
    b = (f0[3:-1, 2:-2][::k, ::k] - f0[1:-3, 2:-2][::k, ::k]) * np.float32(0.5)
    a = a.ravel()
    b = b.ravel()
    ref = f0[inner].ravel()
    g2 = a * a + b * b
    q = int(0.75 * g2.size)
    strong = g2 >= np.partition(g2, q)[q]
    h, w = f0.shape
    fx, fy, _ = grid.window(2, h - 2, 2, w - 2, k)
    tx = float(np.median(fx.ravel()[strong]))
    ty = float(np.median(fy.ravel()[strong]))
    bx, by = _base(*f0.shape, 1)
    px, py = bx[inner], by[inner]
    for _ in range(2):
        wf = cv2.remap(
            f1,
            px + np.float32(tx),
            py + np.float32(ty),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).ravel()
        r = wf - ref
        r -= _mean32(r)  # an offset change is no motion (r.mean(), bit for bit)
        keep = np.abs(r) <= max(3.0 * _trimmed_sigma(r), 1.0)  # movers out
        ak, bk, rk = a[keep], b[keep], r[keep]
        m = np.array([[_dot(ak, ak), _dot(ak, bk)], [_dot(ak, bk), _dot(bk, bk)]], np.float64)
        if m[0, 0] + m[1, 1] < 1.0:
            break
        if np.linalg.cond(m) > 1e6:
            break
        # wf(x + δ) ≈ wf + ∇f·δ, and ∇wf ≈ ∇f0 for small residual motion
        dx, dy = np.linalg.solve(m, -np.array([_dot(ak, rk), _dot(bk, rk)], np.float64))
        tx, ty = tx + float(dx), ty + float(dy)
        if abs(dx) + abs(dy) < 0.01:
            break
    return np.float32(tx), np.float32(ty)


def _sway(
    f0: NDArray[np.float32],
    f1: NDArray[np.float32],
    grid: FlowGrid,
    still: float,
    k: int = 3,
) -> tuple[NDArray[np.float64], int]:
    """Affine motion (2 × 3, cells) frame0 → frame1 of the still background, refined on
    the frames by robust Gauss–Newton from its median flow, and how many cells it read.

    The background is the textured cells (gradient ≥ 3 gray levels, valid flow) of
    every ``k``-th cell whose flow is shorter than ``still`` cells per pair; only those
    cells' gradients and flow are read.

    A camera that sways is not a pure translation: a slight roll or zoom moves the
    corners by a fraction of a pixel the other way, enough for a static high-contrast
    edge to "move" under a translation null (the car park's alerts at 0.16 s, 28.7 s).
    """
    h, w = f0.shape
    m = np.zeros((2, 3))
    inner = (slice(2, h - 2, k), slice(2, w - 2, k))
    a = (f0[2:-2:k, 3:-1:k] - f0[2:-2:k, 1:-3:k]) * np.float32(0.5)
    b = (f0[3:-1:k, 2:-2:k] - f0[1:-3:k, 2:-2:k]) * np.float32(0.5)
    fx, fy, valid = grid.window(2, h - 2, 2, w - 2, k)
    sf = np.float32(still)
    g2 = a * a
    g2 += b * b
    f2 = fx * fx
    f2 += fy * fy
    sel = (g2 >= np.float32(9.0)) & (f2 < sf * sf)
    if valid is not None:
        sel &= valid
    idx = np.flatnonzero(sel)
    if idx.size < 24:
        return m, int(idx.size)
    a, b = a.ravel()[idx], b.ravel()[idx]
    m[0, 2] = _median(fx.ravel()[idx])
    m[1, 2] = _median(fy.ravel()[idx])
    ii, jj = np.divmod(idx, sel.shape[1])  # cell (2 + k·i, 2 + k·j): _base's exact values
    px, py = (jj * k + 2).astype(np.float32), (ii * k + 2).astype(np.float32)
    cx, cy = (w - 1) / 2, (h - 1) / 2
    xc, yc = (px - cx) / w, (py - cy) / w  # centred, scaled: a well-conditioned system
    ref = f0[inner].ravel()[idx]
    p = np.array([m[0, 2], 0.0, 0.0, m[1, 2], 0.0, 0.0])  # about the centre, per width
    px, py = px.reshape(1, -1), py.reshape(1, -1)
    for _ in range(3):
        ux = p[0] + p[1] * xc + p[2] * yc
        uy = p[3] + p[4] * xc + p[5] * yc
        wf = cv2.remap(
            f1,
            (px + ux).astype(np.float32),
            (py + uy).astype(np.float32),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).ravel()
        r = wf - ref
        r -= np.float32(_median(r))
        ok = np.abs(r) <= max(3.0 * _trimmed_sigma(r), 1.0)
        ak, bk, xk, yk = a[ok], b[ok], xc[ok], yc[ok]
        # the inliers' Jacobian rows (float32 products, as before) and the residual as
        # a 7th row: one OpenCV product (float64 sums, no BLAS) gives JᵀJ and Jᵀr
        jac = np.empty((7, ak.size), np.float32)
        jac[0], jac[3], jac[6] = ak, bk, r[ok]
        np.multiply(ak, xk, out=jac[1])
        np.multiply(ak, yk, out=jac[2])
        np.multiply(bk, xk, out=jac[4])
        np.multiply(bk, yk, out=jac[5])
        g = cv2.mulTransposed(jac, False, dtype=cv2.CV_64F)
        hm, jr = np.ascontiguousarray(g[:6, :6]), g[:6, 6]
        ev = cv2.eigen(hm)[1].ravel()  # symmetric: condition number λmax / λmin
        if ev.sum() < 1.0 or ev[-1] <= ev[0] * 1e-8:
            break
        d = np.linalg.solve(hm, -jr)
        p += d
        if abs(d[0]) + abs(d[3]) < 0.01:
            break
    # back to x' = A x + t in cells: u = p0 + p1 (x − cx)/w + p2 (y − cy)/w
    m[0] = [p[1] / w, p[2] / w, p[0] - (p[1] * cx + p[2] * cy) / w]
    m[1] = [p[4] / w, p[5] / w, p[3] - (p[4] * cx + p[5] * cy) / w]
    return m, int(idx.size)


def _expansion(
    fx: NDArray,
    fy: NDArray,
    cells: NDArray[np.bool_],
    k: int = 2,
    *,
    spacing: int = 1,
    shape: tuple[int, int] | None = None,
) -> tuple[int, float] | None:
    """Whether the moving cells' flow radiates from one point in (or near) the frame:
    (+1 outward / −1 inward, the magnitude-weighted share of radial cells), or None.

    A camera moving along its axis makes every static point move along the line
    from the focus of expansion (FOE), by an amount that depends on its depth: no
    affine model fits a dashcam's flow, but the directions still meet at the FOE.
    The FOE is the least-squares point nearest every cell's flow line; parallel
    flows (a pan, a car crossing the view) leave it undefined: None. A cell is
    radial when its flow is within 30° of the FOE → cell direction (or its
    opposite); the cells must lie around the FOE (4 of 8 octants: below a horizon will do).
    Every ``k``-th of the given cells is read; they are ``spacing`` cells apart on the
    evidence grid of ``shape`` (default: the arrays' own).
    """
    h, w = fx.shape if shape is None else shape
    sel = cells[::k, ::k]
    if np.count_nonzero(sel) < 50:
        return None
    # (flat indices, C order: np.nonzero's cells and boolean indexing's values, in
    # the same order, at a fraction of the 2-D nonzero's cost)
    idx = np.flatnonzero(sel)
    u = np.take(fx[::k, ::k], idx).astype(np.float64)
    v = np.take(fy[::k, ::k], idx).astype(np.float64)
    mag = np.hypot(u, v)
    nx, ny = -v / mag, u / mag
    wgt = mag
    wx, wy = wgt * nx, wgt * ny
    axy = _dot(wx, ny)
    a = np.array([[_dot(wx, nx), axy], [axy, _dot(wy, ny)]])
    ev = np.linalg.eigvalsh(a)
    if ev[0] < 0.05 * ev[1]:
        return None  # parallel flow lines (a pan): decided before the cells' positions
    ys, xs = np.divmod(idx, sel.shape[1])
    xs, ys = (xs * (k * spacing)).astype(np.float64), (ys * (k * spacing)).astype(np.float64)
    c = nx * xs + ny * ys
    rhs = np.array([_dot(wx, c), _dot(wy, c)])
    foe = np.linalg.solve(a, rhs)
    if not (-0.25 * w <= foe[0] <= 1.25 * w and -0.25 * h <= foe[1] <= 1.25 * h):
        return None
    rx, ry = xs - foe[0], ys - foe[1]
    rr = np.hypot(rx, ry)
    ok = rr > 2
    cos = (u * rx + v * ry)[ok] / (mag[ok] * rr[ok])
    wm = mag[ok]
    tot = float(wm.sum())
    out = float(wm[cos > 0.866].sum()) / tot
    inw = float(wm[cos < -0.866].sum()) / tot
    octant = ((np.arctan2(ry[ok], rx[ok]) + np.pi) / (np.pi / 4)).astype(int) % 8
    cover = np.bincount(octant, minlength=8) >= max(3, 0.02 * octant.size)
    if cover.sum() < 4:
        return None
    share, sign = (out, 1) if out >= inw else (inw, -1)
    return (sign, share) if share >= 0.6 else None


def _spread(cells: NDArray[np.bool_]) -> bool:
    """Whether ``cells`` lie around the frame: in at least 3 of its 4 quadrants (each
    with ≥ 0.5 % of its cells), as a still background around a big mover does; a
    static overlay (a logo, a timestamp) over a pan sits in one place."""
    h, w = cells.shape
    qs = [cells[: h // 2, : w // 2], cells[: h // 2, w // 2 :], cells[h // 2 :, : w // 2]]
    qs.append(cells[h // 2 :, w // 2 :])
    # (count / size: q.mean() bit for bit, an exact count divided once)
    return sum(np.count_nonzero(q) / q.size >= 0.005 for q in qs if q.size) >= 3


def _camera_from(
    m_cells: NDArray[np.float64], step: int, full: tuple[int, int], kind: str, **kw: Any
) -> CameraMotion:
    """A CameraMotion (full-resolution pixels) from a 2 × 3 displacement matrix in cells."""
    m = np.eye(3)
    m[:2, :2] += m_cells[:, :2]
    m[:2, 2] = m_cells[:, 2] * step
    fh, fw = full
    c = np.array([(fw - 1) / 2, (fh - 1) / 2, 1.0])
    pc = m @ c
    dx, dy = float(pc[0] - c[0]), float(pc[1] - c[1])
    return CameraMotion(
        model="affine",
        matrix=m.tolist(),
        dx=dx,
        dy=dy,
        speed=math.nan,  # filled by the caller, who knows dt and the reference
        direction=math.nan,
        rotation=float(motion.direction(float(m[0, 0]), float(m[1, 0]))),
        scale=float(math.sqrt(abs(np.linalg.det(m[:2, :2])))),
        inlier_fraction=math.nan,
        kind=kind,
        **kw,
    )


# --- whose motion is the camera's ---


def _decide(
    f0: NDArray[np.float32],
    f1: NDArray[np.float32],
    grid: FlowGrid,
    camera: str | None,
    step: int,
    full: tuple[int, int],
    dt: float | None,
    *,
    still_flow: float,
    still_band: tuple[float, float],
    min_inliers: float,
    reference: str,
) -> tuple[CameraMotion, Any, float]:
    """The per-pair camera decision of :func:`flowdir.moving.scene_motion`.

    ``f0``, ``f1`` are the reduced frames and ``grid`` the flow on the evidence grid
    (cells of ``step`` px; flow in cells per pair); ``full`` is the frame's
    full-resolution shape (H, W). The still share, the expansion test and the RANSAC
    fit read every 2nd cell each way (every cell of a grid of ≤ 4000 cells), the sway
    every 3rd: no full-grid pass. Returns the background's motion (full
    resolution px per pair, ``kind``, ``ambiguous``, ``background_share``), the null
    motion for the evidence (that CameraMotion, or a cheaper ``(dx, dy)`` translation
    in px per pair for a still camera's pure sway), and the still share of the
    textured cells.
    """
    h, w = f0.shape
    kk = 2 if h * w > 4000 else 1
    fx, fy, valid = grid.lattice(kk)
    textured = _textured(f0, kk)
    if valid is not None:
        textured &= valid
    n_tex = int(np.count_nonzero(textured))
    sf = np.float32(still_flow / step)
    near = (fx * fx + fy * fy < sf * sf) & textured
    share = float(np.count_nonzero(near)) / n_tex if n_tex else 1.0

    lo, hi = still_band
    kind, ambiguous, moving_cam, support = "still", False, False, share
    fitted: CameraMotion | None = None

    def fit() -> CameraMotion | None:
        return _fit_camera(
            fx,
            fy,
            textured,
            camera,  # type: ignore[arg-type]
            max(2.0 * still_flow, 1.0),
            reference,
            "deg",
            dt,
            step * kk,
            full,
            np.float32(step),  # flow in px per pair
        )

    if camera is not None and n_tex >= 24 and share < 0.6:
        # 1. a camera moving along its axis: flow radiating from a focus in the frame
        radial = _expansion(fx, fy, textured & ~near, 2 // kk, spacing=kk, shape=(h, w))
        if radial is not None and (share < hi or radial[1] >= 0.85):
            moving_cam = True
            kind = "forward" if radial[0] > 0 else "backward"
            ambiguous = radial[1] < 0.7
            fitted = fit()
            moving_cam = fitted is not None
            support = fitted.inlier_fraction if fitted is not None else share
        else:
            # 2. one global motion (RANSAC) against the still background
            fitted = fit()
            inl = math.nan if fitted is None else fitted.inlier_fraction
            spread = _spread(near)
            if fitted is None or fitted.kind == "still":
                ambiguous = share < lo and fitted is None
            elif share >= hi:
                # still background holds; a rival of similar support makes it a split
                ambiguous = inl >= 0.5 * share
            elif share >= lo or (share >= 0.5 * lo and spread):
                # little still, but around the frame (a car filling the view): a fixed
                # camera whose background the mover hides; said to be unsure
                ambiguous = True
                if not spread and inl >= share + 0.3:
                    moving_cam, kind, support = True, fitted.kind, inl
            else:
                moving_cam, kind, support = True, fitted.kind, inl
                ambiguous = inl < min_inliers

    if moving_cam:
        cam = CameraMotion(
            **{
                **fitted.__dict__,
                "kind": kind,
                "ambiguous": bool(ambiguous),
                "background_share": support,
            }
        )
        null: Any = cam
    else:
        # (every 3rd cell: sampling the sway sparser, every 4th, left 131 moving cells
        # on a still car-park pair)
        m, _ = _sway(f0, f1, grid, float(sf))
        cam = _camera_from(
            m, step, full, "still", ambiguous=bool(ambiguous), background_share=share
        )
        if float(np.abs(m[:, :2]).max()) * max(h, w) < 0.05:
            null = (float(m[0, 2]) * step, float(m[1, 2]) * step)  # a translation: cheaper
        else:
            null = cam
        spd, ang, _ = motion.polar(
            cam.dx, cam.dy, dt=dt, reference=reference, noise_floor=still_flow
        )
        cam = CameraMotion(
            **{
                **cam.__dict__,
                "speed": float(spd),
                "direction": float(ang),
                "inlier_fraction": share,
            }
        )
    return cam, null, share


def _textured(f0: NDArray[np.float32], k: int) -> NDArray[np.bool_]:
    """Cells (k·i, k·j) of ``f0`` whose central-difference gradient is ≥ 3 gray levels
    per cell (0 on the grid's border rows and columns, where it is not defined).

    (|Δ/2|² ≥ 9 is |Δ|² ≥ 36 bit for bit: halving is exact and commutes with rounding.)
    """
    h, w = f0.shape
    rows, cols = f0[::k], f0[:, ::k]
    hl, wl = rows.shape[0], cols.shape[1]
    gx = np.zeros((hl, wl), np.float32)
    gy = np.zeros((hl, wl), np.float32)
    j1 = (w - 2) // k + 1  # lattice columns 1 ≤ k·j ≤ w − 2 (j from 1: k·j ≥ 1)
    i1 = (h - 2) // k + 1
    if j1 > 1:
        np.subtract(rows[:, k + 1 : (j1 - 1) * k + 2 : k], rows[:, k - 1 : (j1 - 1) * k : k],
                    out=gx[:, 1:j1])  # fmt: skip
    if i1 > 1:
        np.subtract(cols[k + 1 : (i1 - 1) * k + 2 : k], cols[k - 1 : (i1 - 1) * k : k],
                    out=gy[1:i1])  # fmt: skip
    gx *= gx
    gy *= gy
    gx += gy
    return gx >= np.float32(36.0)
