"""One video's job (its id, options and their fingerprint) and its plan of time chunks."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..video.options import resolve
from .inputs import _hash, video_id


@dataclass(frozen=True)
class Job:
    """One video to analyse: its id, path and :func:`analyze_video` options.

    ``fingerprint`` hashes the id and the options (their
    :meth:`AnalysisOptions.to_dict`): results made with other options are redone,
    not reused.
    """

    video: str
    path: str
    options: dict[str, Any]
    fingerprint: str

    @classmethod
    def make(cls, path: str, options: dict[str, Any]) -> Job:
        """The job of ``path`` with :func:`analyze_video`'s keyword ``options`` (option
        fields and the method's parameters), checked as :class:`AnalysisOptions`."""
        vid = video_id(path)
        checked = resolve(None, options)
        return cls(vid, path, dict(options), _hash(vid, checked.to_dict())[:16])


def one_pass(job: Job) -> bool:
    """Whether ``job`` must run as one chunk: tracks (objects on, the default) and line
    counts follow objects from pair to pair, which chunks analysed apart cannot."""
    return bool(job.options.get("objects", True) or job.options.get("lines"))


def _plan(
    job: Job, probe: dict[str, Any], chunk_seconds: float | None
) -> list[tuple[float | None, float | None]]:
    """Time ranges ``[start, end)`` that tile the video's range, each ≥ ``chunk_seconds``;
    one range for a job that needs :func:`one_pass`.

    Boundaries fall half a frame before a kept frame (one every ``step`` frames,
    counted from the range's first frame), so every chunk starts on the frame one
    pass would have kept and the pair across a boundary belongs to the chunk
    before it. That assumes a constant frame rate; with a variable one, step 1
    still tiles exactly (boundaries between any two frames do).
    """
    start, end = job.options.get("start"), job.options.get("end")
    fps, duration = probe.get("fps"), probe.get("duration")
    stop = end if end is not None else duration
    if not chunk_seconds or not fps or stop is None or one_pass(job):
        return [(start, end)]
    step = int(job.options.get("step", 1))
    first = max(0, math.ceil((start or 0.0) * fps - 1e-6))
    per_chunk = max(step, round(chunk_seconds * fps / step) * step)
    n = max(1, math.floor((stop * fps - first) / per_chunk))
    bounds = [(first + k * per_chunk - 0.5) / fps for k in range(1, n)]
    return list(zip([start, *bounds], [*bounds, end], strict=True))
