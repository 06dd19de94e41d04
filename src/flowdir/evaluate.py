"""Accuracy evaluation: ground truth (Middlebury and synthetic), error metrics, a benchmark.

Conventions: flows are (dx, dy) in pixels, dx right and dy **down** (image axes),
from frame0 to frame1, so that ``frame0(x, y) ≈ frame1(x + dx, y + dy)``.

Metrics (Baker et al., IJCV 2011), averaged over the pixels whose truth is known:

* endpoint error ``EPE = |w − w_gt|`` (px);
* angular error ``AE = arccos((1 + w·w_gt) / (√(1 + |w|²) √(1 + |w_gt|²)))`` (°), the
  angle between the space-time vectors (u, v, 1) and (u_gt, v_gt, 1);
* direction error (°): the angle between the estimated and the true direction of
  motion, on pixels whose true speed is at least ``min_speed`` px. A pixel estimated
  as not moving has no direction and counts as 180°.

All angles come from :mod:`flowdir.motion`.

Synthetic ground truth is exact: textures are sums of sinusoids (band-limited, with
a 1/f² power spectrum like natural images) evaluated at exactly transformed
coordinates, so shifts, rotations and affine motions need no interpolation.
"""

from __future__ import annotations

import math
import os
import statistics
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import motion
from .field import FlowField
from .motion import FlowdirError

__all__ = [
    "DATA_ENV",
    "Pair",
    "Result",
    "Scene",
    "Scores",
    "Summary",
    "Texture",
    "affine_pair",
    "angular_error",
    "benchmark",
    "direction_error",
    "endpoint_error",
    "find_middlebury",
    "fourier_shift",
    "load_dataset",
    "load_middlebury",
    "markdown_table",
    "score",
    "summarize",
    "synthetic_suite",
    "texture",
]

#: Environment variable naming a Middlebury-layout folder.
DATA_ENV = "FLOWDIR_MIDDLEBURY"


# --- metrics ------------------------------------------------------------------------------


def _components(flow: FlowField | ArrayLike, name: str) -> tuple[NDArray, NDArray]:
    if isinstance(flow, FlowField):
        return flow.dx.astype(np.float64), flow.dy.astype(np.float64)
    arr = np.asarray(flow, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[2] != 2:
        raise FlowdirError(f"{name} must be a FlowField or an (H, W, 2) array; got {arr.shape}")
    return arr[..., 0], arr[..., 1]


def _pair(flow: Any, truth: Any) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    u, v = _components(flow, "flow")
    ug, vg = _components(truth, "truth")
    if u.shape != ug.shape:
        raise FlowdirError(f"flow and truth differ in shape: {u.shape} vs {ug.shape}")
    return u, v, ug, vg


def endpoint_error(flow: FlowField | ArrayLike, truth: FlowField | ArrayLike) -> NDArray:
    """Per-pixel endpoint error |w − w_gt| in px."""
    u, v, ug, vg = _pair(flow, truth)
    return np.hypot(u - ug, v - vg)


def angular_error(flow: FlowField | ArrayLike, truth: FlowField | ArrayLike) -> NDArray:
    """Per-pixel angular error of Baker et al. (2011) in degrees, in [0, 180].

    The angle between (u, v, 1) and (u_gt, v_gt, 1), computed as atan2(|a×b|, a·b)
    (the arccos formula's value, without its rounding trouble near 0°).
    """
    u, v, ug, vg = _pair(flow, truth)
    dot = 1.0 + u * ug + v * vg
    cross = np.sqrt((v - vg) ** 2 + (ug - u) ** 2 + (u * vg - v * ug) ** 2)
    # (dot, cross) as a vector with y up: its direction from +x is the angle sought.
    return motion.direction(dot, cross, y_axis="up", units="deg")


def direction_error(
    flow: FlowField | ArrayLike, truth: FlowField | ArrayLike, *, min_speed: float = 0.5
) -> NDArray:
    """Per-pixel angle (°, in [0, 180]) between estimated and true motion directions.

    NaN where the true speed is below ``min_speed`` px (the direction is not defined
    well enough to judge). Where the estimate is zero it has no direction: 180°.
    """
    u, v, ug, vg = _pair(flow, truth)
    # The estimate expressed relative to the truth's direction: (w·w_gt, w_gt×w).
    along = u * ug + v * vg
    across = ug * v - vg * u
    err = np.abs(motion.direction(along, across, y_axis="up", units="deg"))
    err = np.where(np.isnan(err), 180.0, err)
    return np.where(np.hypot(ug, vg) >= min_speed, err, np.nan)


@dataclass(frozen=True)
class Scores:
    """Mean errors over the known pixels of one pair."""

    epe: float
    ae: float
    direction: float
    pixels: int


def score(
    flow: FlowField | ArrayLike, truth: FlowField | ArrayLike, *, min_speed: float = 0.5
) -> Scores:
    """Mean EPE (px), AE (°) and direction error (°) over the pixels ``truth`` knows.

    The estimate's own ``valid`` mask is ignored: every known pixel counts, as in the
    Middlebury evaluation. The direction error is NaN when no pixel moves ≥ ``min_speed``.

    Examples
    --------
    >>> import numpy as np
    >>> truth = np.zeros((4, 4, 2)); flow = truth + [3.0, 4.0]
    >>> s = score(flow, truth)
    >>> s.epe, round(s.ae, 4)
    (5.0, 78.6901)
    """
    known = truth.mask if isinstance(truth, FlowField) else np.ones(np.shape(truth)[:2], bool)
    if not known.any():
        raise FlowdirError("truth has no known pixel")
    epe = endpoint_error(flow, truth)[known]
    ae = angular_error(flow, truth)[known]
    de = direction_error(flow, truth, min_speed=min_speed)[known]
    de = de[~np.isnan(de)]
    return Scores(
        float(epe.mean()),
        float(ae.mean()),
        float(de.mean()) if de.size else math.nan,
        int(known.sum()),
    )


# --- ground truth -----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Pair:
    """Two frames and the true flow from the first to the second."""

    name: str
    frame0: NDArray
    frame1: NDArray
    truth: FlowField
    dataset: str = ""


def _repo_root() -> Path:
    return Path(__file__).resolve().parents[2]


def find_middlebury(path: str | os.PathLike[str] | None = None) -> Path | None:
    """The Middlebury folder to use, or None when there is none.

    ``path`` when given (FlowdirError if it is not a folder), else ``$FLOWDIR_MIDDLEBURY``,
    else ``shared/data/middlebury`` next to the repository root or above it
    (``../shared/data/middlebury`` for a checkout beside ``shared``).
    """
    if path is not None:
        p = Path(path)
        if not p.is_dir():
            raise FlowdirError(f"--data {p}: no such folder")
        return p
    env = os.environ.get(DATA_ENV)
    if env:
        p = Path(env)
        if not p.is_dir():
            raise FlowdirError(f"${DATA_ENV}={env}: no such folder")
        return p
    root = _repo_root()
    for base in root.parents:
        candidate = base / "shared" / "data" / "middlebury"
        if candidate.is_dir():
            return candidate
    return None


def load_middlebury(
    root: str | os.PathLike[str], *, names: Iterable[str] | None = None, color: bool = False
) -> list[Pair]:
    """The sequences under ``root`` in Middlebury layout, frames 10 → 11 with their truth.

    Each subfolder with ``flow10.flo`` and ``gray_frame10.png``/``gray_frame11.png``
    (``color_frame1x.png`` with ``color``, when present) is one pair; frames are
    uint8, gray (or BGR). Truth pixels marked unknown are invalid.

    Raises
    ------
    FlowdirError
        When ``root`` holds no sequence, or a requested name is missing.
    """
    import cv2

    from .io import read_flow

    base = Path(root)
    found = (
        sorted(
            d.name
            for d in base.iterdir()
            if d.is_dir() and (d / "flow10.flo").is_file() and (d / "gray_frame10.png").is_file()
        )
        if base.is_dir()
        else []
    )
    if not found:
        raise FlowdirError(f"{base}: no Middlebury sequence (folders with flow10.flo) found")
    wanted = found if names is None else list(names)
    missing = [n for n in wanted if n not in found]
    if missing:
        raise FlowdirError(f"{base}: no sequence {missing[0]!r}; found {', '.join(found)}")
    pairs = []
    for name in wanted:
        d = base / name
        kind, flag = ("color", cv2.IMREAD_COLOR) if color else ("gray", cv2.IMREAD_GRAYSCALE)
        if color and not (d / "color_frame10.png").is_file():
            kind, flag = "gray", cv2.IMREAD_GRAYSCALE
        frames = []
        for k in (10, 11):
            f = d / f"{kind}_frame{k}.png"
            img = cv2.imdecode(np.fromfile(f, np.uint8), flag) if f.is_file() else None
            if img is None:
                raise FlowdirError(f"{f}: missing or not an image")
            frames.append(img)
        truth = read_flow(d / "flow10.flo")
        if truth.shape != frames[0].shape[:2]:
            raise FlowdirError(
                f"{d}: flow10.flo is {truth.shape}, the frames {frames[0].shape[:2]}"
            )
        pairs.append(Pair(name, frames[0], frames[1], truth, dataset="middlebury"))
    return pairs


def _read_image(f: Path, color: bool) -> NDArray:
    import cv2

    flag = cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE
    img = cv2.imdecode(np.fromfile(f, np.uint8), flag) if f.is_file() else None
    if img is None:
        raise FlowdirError(f"{f}: missing or not an image")
    return img


def _checked_pair(name: str, f0: Path, f1: Path, flow: Path, dataset: str, color: bool) -> Pair:
    from .io import read_flow

    a, b = _read_image(f0, color), _read_image(f1, color)
    truth = read_flow(flow)
    if a.shape != b.shape or truth.shape != a.shape[:2]:
        raise FlowdirError(
            f"{name}: frames {a.shape[:2]} and {b.shape[:2]}, truth {truth.shape}: sizes differ"
        )
    return Pair(name, a, b, truth, dataset=dataset)


def load_dataset(
    root: str | os.PathLike[str], *, color: bool = False, name: str | None = None
) -> list[Pair]:
    """Every pair with ground truth under ``root``, in any of three layouts.

    * Middlebury: ``<seq>/gray_frame10.png``, ``gray_frame11.png``, ``flow10.flo``
      (:func:`load_middlebury`);
    * Sintel-like: ``<pair>/frame0.png``, ``frame1.png``, ``flow.flo`` (or ``flow.png``
      in KITTI's 16-bit encoding, or ``flow.npy``);
    * KITTI: ``image_2/NNNNNN_10.png``, ``NNNNNN_11.png`` with
      ``flow_occ/NNNNNN_10.png`` (or ``flow_noc``) as truth; pixels KITTI marks
      invalid are unknown.

    Parameters
    ----------
    root : path
        The data set's folder.
    color : bool
        Read the frames as BGR instead of gray.
    name : str, optional
        The data set's label in results (default: the folder's name).

    Returns
    -------
    list of Pair
        Sorted by name; ``dataset`` is ``name``.

    Raises
    ------
    FlowdirError
        When ``root`` is not a folder or holds no pair in any layout.
    """
    base = Path(root)
    if not base.is_dir():
        raise FlowdirError(f"{base}: no such folder")
    label = name or base.resolve().name
    kitti = base / "image_2"
    if kitti.is_dir():
        truth_dir = next((base / d for d in ("flow_occ", "flow_noc") if (base / d).is_dir()), None)
        if truth_dir is None:
            raise FlowdirError(f"{base}: KITTI layout without flow_occ/ or flow_noc/")
        pairs = []
        for f0 in sorted(kitti.glob("*_10.png")):
            stem = f0.name[: -len("_10.png")]
            f1, flow = kitti / f"{stem}_11.png", truth_dir / f0.name
            if f1.is_file() and flow.is_file():
                pairs.append(_checked_pair(stem, f0, f1, flow, label, color))
        if not pairs:
            raise FlowdirError(f"{base}: no KITTI pair (image_2/NNNNNN_10.png, _11.png) found")
        return pairs
    subs = sorted(d for d in base.iterdir() if d.is_dir())
    if any((d / "flow10.flo").is_file() for d in subs):
        return [
            Pair(p.name, p.frame0, p.frame1, p.truth, dataset=label)
            for p in load_middlebury(base, color=color)
        ]
    pairs = []
    for d in subs:
        names = ("flow.flo", "flow.png", "flow.npy")
        flow = next((d / f for f in names if (d / f).is_file()), None)
        if flow is not None and (d / "frame0.png").is_file():
            pairs.append(
                _checked_pair(d.name, d / "frame0.png", d / "frame1.png", flow, label, color)
            )
    if not pairs:
        raise FlowdirError(
            f"{base}: no pair found (Sintel layout <pair>/frame0.png, frame1.png, flow.flo; "
            "KITTI layout image_2/, flow_occ/; or Middlebury layout)"
        )
    return pairs


# --- synthetic textures and motions --------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Texture:
    """A band-limited texture: ``T(x, y) = mean + Σ a_k cos(2π f_k·(x, y) + φ_k)``.

    ``freqs`` (K, 2) in cycles/px, ``phases`` (K,) rad, ``amps`` (K,) gray levels.
    Being analytic, it can be rendered at exactly transformed coordinates.
    """

    freqs: NDArray[np.float64]
    phases: NDArray[np.float64]
    amps: NDArray[np.float64]
    mean: float = 128.0

    @classmethod
    def random(
        cls,
        seed: int,
        *,
        components: int = 160,
        min_frequency: float = 1 / 64,
        max_frequency: float = 0.25,
        std: float = 35.0,
        mean: float = 128.0,
        periodic: tuple[int, int] | None = None,
    ) -> Texture:
        """A random texture with equal energy per octave (a 1/f² power spectrum).

        Parameters
        ----------
        seed : int
        components : int
            Number of sinusoids.
        min_frequency, max_frequency : float
            Frequency band, cycles/px. Keep ``max_frequency`` ≤ 0.25 so that motions
            that compress the texture do not alias.
        std, mean : float
            Standard deviation and mean of the gray values.
        periodic : (H, W), optional
            Round the frequencies to the DFT grid of an H×W image, so the rendered
            image tiles seamlessly (and :func:`fourier_shift` moves it exactly).
        """
        if not 0 < min_frequency < max_frequency <= 0.5:
            raise FlowdirError("need 0 < min_frequency < max_frequency ≤ 0.5 cycles/px")
        rng = np.random.default_rng(seed)
        f = np.exp(rng.uniform(math.log(min_frequency), math.log(max_frequency), components))
        theta = rng.uniform(0, 2 * math.pi, components)
        ux, uy = motion.unit_vector(theta, units="rad", y_axis="up")  # (cos θ, sin θ)
        freqs = np.stack([f * ux, f * uy], axis=1)
        if periodic is not None:
            h, w = periodic
            freqs = np.stack([np.round(freqs[:, 0] * w) / w, np.round(freqs[:, 1] * h) / h], 1)
            freqs[(freqs == 0).all(axis=1)] = (1.0 / w, 0.0)
        phases = rng.uniform(0, 2 * math.pi, components)
        amps = np.full(components, std * math.sqrt(2.0 / components))
        return cls(freqs, phases, amps, mean)

    def sample(self, x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """T at arbitrary points (x right, y down, px)."""
        x = np.asarray(x, np.float64)
        y = np.asarray(y, np.float64)
        arg = (
            2
            * math.pi
            * (np.multiply.outer(x, self.freqs[:, 0]) + np.multiply.outer(y, self.freqs[:, 1]))
        )
        return self.mean + np.cos(arg + self.phases) @ self.amps

    def render(
        self,
        shape: tuple[int, int],
        *,
        matrix: ArrayLike | None = None,
        offset: ArrayLike = (0.0, 0.0),
    ) -> NDArray[np.float32]:
        """The image ``I(x, y) = T(M·(x, y) + offset)`` on the pixel grid of ``shape``.

        An affine map of the coordinates keeps every term a sinusoid, separable in x
        and y, so rendering is two small complex matrix products, exact to float64.
        """
        h, w = shape
        m = np.eye(2) if matrix is None else np.asarray(matrix, np.float64).reshape(2, 2)
        g = self.freqs @ m  # f·(M p) = (Mᵀ f)·p
        psi = 2 * math.pi * (self.freqs @ np.asarray(offset, np.float64)) + self.phases
        ex = np.exp(1j * (2 * math.pi * np.outer(g[:, 0], np.arange(w)) + psi[:, None]))
        ey = np.exp(1j * 2 * math.pi * np.outer(np.arange(h), g[:, 1]))
        img = self.mean + (ey @ (self.amps[:, None] * ex)).real
        return img.astype(np.float32)


def texture(
    shape: tuple[int, int], seed: int = 0, *, periodic: bool = True, **kwargs: Any
) -> NDArray[np.float32]:
    """A random band-limited texture image (float32, mean 128, std ≈ 35 gray levels).

    With ``periodic`` (the default) it tiles seamlessly, so :func:`fourier_shift` and
    ``np.roll`` move it exactly. Other keywords go to :meth:`Texture.random`.

    Examples
    --------
    >>> img = texture((48, 64), seed=1)
    >>> img.shape, img.dtype.name, 100 < float(img.mean()) < 156
    ((48, 64), 'float32', True)
    """
    tex = Texture.random(seed, periodic=tuple(shape) if periodic else None, **kwargs)
    return tex.render(shape)


def fourier_shift(image: ArrayLike, dx: float, dy: float) -> NDArray[np.float32]:
    """``image`` moved by (dx, dy) px (right, down) with a Fourier phase shift.

    The image is taken as periodic: exact for a periodic band-limited image (e.g.
    :func:`texture`), and for integer shifts equal to ``np.roll``. Content leaving one
    side re-enters on the other, so the flow from ``image`` to the result is (dx, dy)
    at every pixel.
    """
    img = np.asarray(image, np.float64)
    if img.ndim != 2:
        raise FlowdirError(f"fourier_shift needs a 2-D image; got shape {img.shape}")
    h, w = img.shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    phase = np.exp(-2j * math.pi * (fx * dx + fy * dy))
    return np.fft.ifft2(np.fft.fft2(img) * phase).real.astype(np.float32)


def affine_pair(
    shape: tuple[int, int],
    matrix: ArrayLike,
    offset: ArrayLike = (0.0, 0.0),
    *,
    seed: int = 0,
    name: str = "affine",
    center: ArrayLike | None = None,
) -> Pair:
    """A texture under the affine motion ``p ↦ c + A (p − c) + t`` (px, y down).

    ``c`` is ``center`` (default: the frame centre), ``A`` = ``matrix``, ``t`` = ``offset``.
    The true flow at p is ``(A − I)(p − c) + t``. Note that with y down a rotation
    matrix ``[[cos θ, −sin θ], [sin θ, cos θ]]`` turns the picture clockwise on screen.
    """
    h, w = shape
    a = np.asarray(matrix, np.float64).reshape(2, 2)
    t = np.asarray(offset, np.float64)
    c = np.array([(w - 1) / 2, (h - 1) / 2]) if center is None else np.asarray(center, np.float64)
    tex = Texture.random(seed)
    inv = np.linalg.inv(a)
    frame0 = tex.render(shape)
    # frame1(q) = frame0(p) with q = c + A(p − c) + t  ⇒  p = A⁻¹ q + (c − A⁻¹(c + t))
    frame1 = tex.render(shape, matrix=inv, offset=c - inv @ (c + t))
    gx, gy = np.meshgrid(np.arange(w) - c[0], np.arange(h) - c[1])
    d = a - np.eye(2)
    dx = d[0, 0] * gx + d[0, 1] * gy + t[0]
    dy = d[1, 0] * gx + d[1, 1] * gy + t[1]
    return Pair(name, frame0, frame1, FlowField(dx, dy, method="truth"), dataset="synthetic")


@dataclass(frozen=True, eq=False)
class Scene:
    """A textured disc moving over a textured background that a camera pan moves.

    All motions are on-screen displacements per frame in px, x right and y **down**.

    Attributes
    ----------
    shape : (H, W)
    foreground : Texture
        The object's texture; it moves with the object.
    background : Texture or None
        The background's texture; None makes the object fill the whole frame (a pure
        translation by ``velocity``).
    velocity : (vx, vy)
        The object's motion, px/frame.
    pan : (px, py)
        The background's motion, px/frame: a camera panning right makes it (−s, 0).
    radius : float
        Object radius, px.
    center : (x, y) or None
        Object centre in frame 0 (default: the frame centre).
    edge : float
        Width (px) of the object's linear alpha ramp, which keeps its edge band-limited.
    """

    shape: tuple[int, int]
    foreground: Texture
    background: Texture | None = None
    velocity: tuple[float, float] = (1.0, 0.0)
    pan: tuple[float, float] = (0.0, 0.0)
    radius: float = 20.0
    center: tuple[float, float] | None = None
    edge: float = 1.0

    @classmethod
    def random(
        cls,
        shape: tuple[int, int],
        seed: int = 0,
        *,
        velocity: tuple[float, float] = (1.0, 0.0),
        pan: tuple[float, float] = (0.0, 0.0),
        background: bool = True,
        radius: float | None = None,
        center: tuple[float, float] | None = None,
    ) -> Scene:
        """A scene with random textures from ``seed`` (radius default: ¼ of the short side)."""
        fg = Texture.random(seed, mean=140.0)
        bg = Texture.random(seed + 1, mean=110.0) if background else None
        r = min(shape) / 4 if radius is None else radius
        return cls(tuple(shape), fg, bg, tuple(velocity), tuple(pan), float(r), center)  # type: ignore[arg-type]

    def _center(self, k: float) -> NDArray[np.float64]:
        h, w = self.shape
        c0 = np.array([(w - 1) / 2, (h - 1) / 2] if self.center is None else self.center, float)
        return c0 + k * np.asarray(self.velocity, float)

    def _alpha(self, k: float) -> NDArray[np.float64]:
        h, w = self.shape
        c = self._center(k)
        gx, gy = np.meshgrid(np.arange(w) - c[0], np.arange(h) - c[1])
        dist = np.sqrt(gx**2 + gy**2)
        return np.clip(0.5 - (dist - self.radius) / self.edge, 0.0, 1.0)

    def frame(self, k: float) -> NDArray[np.float32]:
        """Frame ``k`` (float32 gray levels; k may be fractional)."""
        vx, vy = self.velocity
        fg = self.foreground.render(self.shape, offset=(-k * vx, -k * vy))
        if self.background is None:
            return fg
        px, py = self.pan
        bg = self.background.render(self.shape, offset=(-k * px, -k * py))
        a = self._alpha(k)
        return (a * fg + (1 - a) * bg).astype(np.float32)

    def flow(self, k: float = 0) -> FlowField:
        """The true flow from frame ``k`` to frame ``k + 1``: the object's velocity on its
        pixels (alpha ≥ ½), the pan elsewhere."""
        h, w = self.shape
        vx, vy = self.velocity
        if self.background is None:
            return FlowField(np.full((h, w), vx), np.full((h, w), vy), method="truth")
        on = self._alpha(k) >= 0.5
        px, py = self.pan
        return FlowField(np.where(on, vx, px), np.where(on, vy, py), method="truth")

    def pair(self, k: float = 0, name: str = "scene") -> Pair:
        """Frames k, k + 1 and their true flow."""
        return Pair(name, self.frame(k), self.frame(k + 1), self.flow(k), dataset="synthetic")


def synthetic_suite(shape: tuple[int, int] = (192, 256), seed: int = 0) -> list[Pair]:
    """Six pairs with exact ground truth, for checking and benchmarking estimators.

    ``shift-subpixel`` (Fourier phase shift by (0.37, −0.81) px), ``shift-large``
    (5.6, −3.2) px, ``rotation`` (2° clockwise on screen about the centre), ``affine``
    (zoom, shear and shift), ``object`` (a disc moving (2.6, −1.4) px over a static
    background), ``pan-object`` (background panning (−1.8, 0.6) px with a disc moving
    (2.2, 1.5) px against it).
    """
    tex = texture(shape, seed)
    sub = (0.37, -0.81)
    pairs = [
        Pair(
            "shift-subpixel",
            tex,
            fourier_shift(tex, *sub),
            FlowField(np.full(shape, sub[0]), np.full(shape, sub[1]), method="truth"),
            dataset="synthetic",
        ),
        Scene(tuple(shape), Texture.random(seed + 1), velocity=(5.6, -3.2)).pair(
            name="shift-large"
        ),
    ]
    c, s = motion.unit_vector(2.0, y_axis="up")  # (cos 2°, sin 2°)
    rot = [[c, -s], [s, c]]  # with y down this turns the picture clockwise on screen
    pairs.append(affine_pair(shape, rot, seed=seed + 2, name="rotation"))
    pairs.append(
        affine_pair(
            shape, [[1.03, 0.02], [-0.015, 0.98]], (1.2, -0.7), seed=seed + 3, name="affine"
        )
    )
    pairs.append(Scene.random(shape, seed + 4, velocity=(2.6, -1.4)).pair(name="object"))
    pairs.append(
        Scene.random(shape, seed + 6, velocity=(2.2, 1.5), pan=(-1.8, 0.6)).pair(name="pan-object")
    )
    return pairs


# --- the benchmark --------------------------------------------------------------------------


@dataclass(frozen=True)
class Result:
    """One method on one pair: mean errors and the median time of ``repeat`` runs."""

    dataset: str
    sequence: str
    method: str
    epe: float
    ae: float
    direction: float
    ms: float


@dataclass(frozen=True)
class Summary:
    """One method on one dataset: means over its pairs, median ms per pair."""

    dataset: str
    method: str
    epe: float
    ae: float
    direction: float
    ms: float
    pairs: int
    per_sequence: dict[str, float] = field(default_factory=dict)


Estimator = Callable[[NDArray, NDArray], FlowField | NDArray]


def benchmark(
    pairs: Sequence[Pair],
    methods: Mapping[str, Estimator] | Iterable[str],
    *,
    repeat: int = 3,
    progress: Callable[[Result], None] | None = None,
) -> list[Result]:
    """Score and time each method on each pair.

    Parameters
    ----------
    pairs : sequence of Pair
    methods : iterable of registry names, or mapping name -> ``f(frame0, frame1)``
        returning a FlowField or an (H, W, 2) array.
    repeat : int
        Timed runs per pair after one untimed warm-up run (which gives the flow that is
        scored); the median counts.
    progress : callable, optional
        Called with each Result as it is ready.

    The timed runs go round-robin over the methods on one pair (in reverse every other
    round), so that changes in machine load hit every method alike.
    """
    from .estimators import estimate

    if isinstance(methods, Mapping):
        fns = dict(methods)
    else:
        fns = {m: (lambda a, b, _m=m: estimate(a, b, method=_m)) for m in methods}
    if repeat < 1:
        raise FlowdirError(f"repeat must be ≥ 1; got {repeat}")
    results = []
    names = list(fns)
    for pair in pairs:
        scores = {n: score(fns[n](pair.frame0, pair.frame1), pair.truth) for n in names}
        times: dict[str, list[float]] = {n: [] for n in names}
        for k in range(repeat):
            # Round-robin, reversed every other round, so that a change in machine load
            # falls on every method alike.
            for n in names if k % 2 == 0 else names[::-1]:
                t0 = time.perf_counter()
                fns[n](pair.frame0, pair.frame1)
                times[n].append(time.perf_counter() - t0)
        for n in names:
            s = scores[n]
            r = Result(pair.dataset, pair.name, n, s.epe, s.ae, s.direction,
                       1000 * statistics.median(times[n]))  # fmt: skip
            results.append(r)
            if progress is not None:
                progress(r)
    return results


def summarize(results: Iterable[Result]) -> list[Summary]:
    """Per dataset and method: mean EPE/AE/direction over pairs, median ms per pair."""
    groups: dict[tuple[str, str], list[Result]] = {}
    for r in results:
        groups.setdefault((r.dataset, r.method), []).append(r)
    out = []
    for (dataset, method), rs in groups.items():
        dirs = [r.direction for r in rs if not math.isnan(r.direction)]
        out.append(
            Summary(
                dataset,
                method,
                statistics.fmean(r.epe for r in rs),
                statistics.fmean(r.ae for r in rs),
                statistics.fmean(dirs) if dirs else math.nan,
                statistics.median(r.ms for r in rs),
                len(rs),
                {r.sequence: r.epe for r in rs},
            )
        )
    return out


def markdown_table(summaries: Iterable[Summary], *, baseline: str | None = "dis-fast") -> str:
    """A Markdown table of summaries: EPE, AE, direction error, ms per pair.

    With ``baseline`` among the methods, a column gives each time as a multiple of
    the baseline's (measured in the same run, so comparable across machines).
    """
    rows = list(summaries)
    base = next((s.ms for s in rows if s.method == baseline), None)
    head = ["method", "mean EPE (px)", "mean AE (°)", "direction error (°)", "median ms per pair"]
    if base:
        head.append(f"× {baseline} time")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in rows:
        ms = f"{s.ms:,.0f}" if s.ms >= 100 else f"{s.ms:.1f}"
        cells = [s.method, f"{s.epe:.3f}", f"{s.ae:.2f}", f"{s.direction:.2f}", ms]
        if base:
            cells.append(f"{s.ms / base:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
