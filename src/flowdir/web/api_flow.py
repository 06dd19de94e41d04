"""``POST /api/v1/flow``: two images → direction and speed statistics (and pictures).

The answer is what ``flowdir pair --json`` prints, computed by the same library
calls (:func:`flowdir.web.pairs.analyse_pair`); with ``pictures=true`` it also
carries the colour-coded flow with its legend, the arrows over the first image and
the rose plot as PNG data URLs. The flow is computed in worker threads, at most
``app.state.flow_limiter`` pairs at once.
"""

from __future__ import annotations

import functools
import re
from typing import Annotated, Any, Literal

import anyio
import cv2
import numpy as np
from fastapi import APIRouter, File, Form, Request, UploadFile
from fastapi.responses import JSONResponse

from .. import motion
from ..field import Region
from ..motion import FlowdirError
from ..video.options import AnalysisOptions, OptionError
from ..viz import pair_pictures
from .errors import ApiError
from .pairs import analyse_pair, data_url

__all__ = ["MAX_PIXELS", "router"]

router = APIRouter(prefix="/api/v1", tags=["flow"])

#: Largest frame accepted (pixels); a 8K frame has 33 million.
MAX_PIXELS = 40_000_000

ReferenceName = Literal[tuple(motion.REFERENCES)]  # type: ignore[valid-type]
# Which request field a library message is about, from the name it starts with.
_FIELD = re.compile(r"^(frame0|frame1|dt|fps|method|region|noise_floor)\b")
_FIELD_NAMES = {"region": "roi"}


def _header_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from an image's header, without decoding it; None if unknown.

    Pillow (installed with matplotlib) reads only the header when it opens a file
    (PNG IHDR, JPEG SOF, BMP, TIFF, WebP, …); its format plugins are asked here
    directly, as ``Image.open`` does, but without its own pixel limit, so that the
    answer can say how large the image is. Formats Pillow does not know are left
    to OpenCV.
    """
    import io

    from PIL import Image

    Image.init()
    prefix = data[:16]
    for fmt in Image.ID:
        factory, accept = Image.OPEN[fmt]
        try:
            if accept is not None and not accept(prefix):
                continue
            im = factory(io.BytesIO(data), None)
        except Exception:  # not this format (or a broken header): try the next
            continue
        try:
            return im.size
        finally:
            im.close()
    return None


def _too_large(name: str, w: int, h: int) -> ApiError:
    return ApiError(
        413, f"{name} is {w}×{h} px; this server takes at most {MAX_PIXELS / 1e6:g} MP", name
    )


def _decode(name: str, data: bytes, filename: str | None) -> np.ndarray:
    """An uploaded image as OpenCV reads it (BGR or gray, any depth).

    Its size is read from the header first: a small file of a huge image (a
    decompression bomb) is refused before it is decoded.
    """
    if not data:
        raise ApiError(422, f"{name} is empty", name)
    size = _header_size(data)
    if size is not None and size[0] * size[1] > MAX_PIXELS:
        raise _too_large(name, *size)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        shown = f" ({filename!r})" if filename else ""
        raise ApiError(422, f"{name}{shown} is not an image OpenCV can decode", name)
    h, w = img.shape[:2]
    if h * w > MAX_PIXELS:
        raise _too_large(name, w, h)
    return img


def _rgb(img: np.ndarray) -> np.ndarray:
    """OpenCV's BGR(A) as RGB for the pictures; gray stays gray."""
    return img[..., 2::-1] if img.ndim == 3 and img.shape[2] >= 3 else img


def _field(exc: FlowdirError) -> str | None:
    m = _FIELD.match(str(exc))
    return None if m is None else _FIELD_NAMES.get(m.group(1), m.group(1))


def _compute(
    frame0: tuple[bytes, str | None],
    frame1: tuple[bytes, str | None],
    with_pictures: bool,
    **kw: Any,
) -> dict[str, Any]:
    img0, img1 = _decode("frame0", *frame0), _decode("frame1", *frame1)
    answer, flow, stats, hist = analyse_pair(img0, img1, **kw)
    if with_pictures:
        pngs = pair_pictures(_rgb(img0), flow, stats, hist, kw["reference"])
        answer["pictures"] = {k: data_url(v) for k, v in pngs.items()}
    return answer


@router.post(
    "/flow",
    summary="Direction and speed between two images (optical flow statistics)",
    responses={
        200: {"description": "As `flowdir pair --json`; `pictures` with pictures=true."},
        413: {"description": "An image is larger than the server's limit."},
        422: {"description": "Bad input; `field` names it (frame0, frame1, method, roi, …)."},
    },
)
async def post_flow(
    request: Request,
    frame0: Annotated[UploadFile, File(description="The first image (PNG, JPEG, TIFF, …).")],
    frame1: Annotated[UploadFile, File(description="The second image, of the same size.")],
    method: Annotated[str, Form(description="Preset or method (`flowdir methods`).")] = (
        "balanced"
    ),
    dt: Annotated[float | None, Form(gt=0, description="Seconds between the images.")] = None,
    fps: Annotated[float | None, Form(gt=0, description="Frame rate, instead of dt.")] = None,
    reference: Annotated[ReferenceName, Form(description="Reference of the direction.")] = (  # type: ignore[valid-type]
        "right-ccw"
    ),
    y_axis: Annotated[Literal["down", "up"], Form(description="Sign of vy.")] = "down",
    roi: Annotated[
        str | None, Form(description="Only this region: 'x,y,w,h' or 'x1,y1 x2,y2 x3,y3' (px).")
    ] = None,
    camera: Annotated[
        Literal["affine", "homography", "none"], Form(description="Global-motion model.")
    ] = "affine",
    noise_floor: Annotated[float | None, Form(ge=0, description="Still below this, px.")] = None,
    consistency: Annotated[bool, Form(description="Forward–backward check.")] = True,
    bins: Annotated[int, Form(ge=4, le=360, description="Direction histogram bins.")] = 16,
    expect: Annotated[str | None, Form(description="Expected direction, '90±30'.")] = None,
    pictures: Annotated[bool, Form(description="Add the pictures as PNG data URLs.")] = False,
) -> JSONResponse:
    try:
        checked = AnalysisOptions.parse({"method": method, "roi": roi, "expect": expect})
    except OptionError as exc:
        raise ApiError(422, str(exc), exc.field) from None
    expectation = checked.expect
    if isinstance(expectation, dict):
        raise ApiError(422, f"expect: one direction, like 90±30; got {expect!r}", "expect")
    named = "=" in (roi or "")  # an unnamed region stays unnamed: the answer's roi is as given
    regions = [r if named else Region(None, r.rect, r.polygon) for r in checked.regions]
    if dt is not None and fps is not None:
        raise ApiError(422, "give dt or fps, not both", "fps")
    limiter: anyio.CapacityLimiter = request.app.state.flow_limiter
    work = functools.partial(
        _compute,
        (await frame0.read(), frame0.filename),
        (await frame1.read(), frame1.filename),
        pictures,
        method=method,
        dt=dt,
        fps=fps,
        reference=reference,
        y_axis=y_axis,
        region=regions[0] if regions else None,
        camera=None if camera == "none" else camera,
        noise_floor=noise_floor,
        consistency=consistency,
        bins=bins,
        expect=expectation,
    )
    try:
        answer = await anyio.to_thread.run_sync(work, limiter=limiter)
    except FlowdirError as exc:
        raise ApiError(422, str(exc), _field(exc)) from None
    return JSONResponse(answer)
