"""A video job's options (a JSON object) → one :class:`~flowdir.video.AnalysisOptions`.

The names and meanings follow ``flowdir video``'s options (``--roi`` → ``roi``,
``--expect`` → ``expect``, ``--camera none`` → ``"camera": "none"`` …); see
docs/web.md. :meth:`AnalysisOptions.parse` checks them all before a job is queued,
so that a bad option is a 422 naming it (``options.method``), not a job that fails
later; ``annotate`` is the web's own.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

from ..video.options import AnalysisOptions, OptionError

__all__ = ["KEYS", "OptionError", "Plan", "check_video_options", "video_plan"]

#: The options a job takes: those of :class:`AnalysisOptions` a server offers, and
#: ``annotate`` (also write the annotated video).
KEYS = (
    "method", "params", "reference", "roi", "grid", "expect", "alert_after", "hysteresis",
    "camera", "compensate", "noise_floor", "smooth", "step", "scale", "start", "end",
    "max_frames", "m_per_px", "objects", "line", "min_area", "min_speed", "count_bin",
    "annotate",
)  # fmt: skip


class Plan(NamedTuple):
    """A video job's options, parsed: the analysis's, and whether to annotate."""

    options: AnalysisOptions
    annotate: bool


def video_plan(options: Mapping[str, Any]) -> Plan:
    """The job's JSON ``options`` read; an :class:`OptionError` on ``options.NAME``."""
    if not isinstance(options, Mapping):
        raise OptionError("options", "options must be a JSON object of keyword options")
    unknown = [k for k in options if k not in KEYS]
    if unknown:
        field = f"options.{unknown[0]}"
        raise OptionError(field, f"{field} is not an option; the options are: {', '.join(KEYS)}")
    annotate = options.get("annotate", False)
    if not isinstance(annotate, bool):
        raise OptionError("options.annotate", f"annotate must be true or false; got {annotate!r}")
    try:
        analysis = AnalysisOptions.parse({k: v for k, v in options.items() if k != "annotate"})
    except OptionError as exc:  # params.levels is reported as options.params
        raise OptionError(f"options.{exc.field.split('.')[0]}", str(exc)) from None
    return Plan(analysis, annotate)


def check_video_options(options: dict[str, Any]) -> dict[str, Any]:
    """The options as they will be stored with the job, after every check."""
    video_plan(options)
    return dict(options)
