"""Direction and speed over time: videos, image sequences and cameras, streamed.

One module per job:

* :mod:`~flowdir.video.sources` — frames with true timestamps from files, image
  sequences and cameras (:func:`open_source`);
* :mod:`~flowdir.video.options` — :class:`AnalysisOptions`, every option of an analysis,
  validated, with the text forms the CLI, web and batch share;
* :mod:`~flowdir.video.pipeline` — the streaming pipeline (:func:`track`), the whole
  job (:func:`analyze_video`) and :func:`replay` of stored rows;
* :mod:`~flowdir.video.temporal` — expected direction, alerts and smoothing across pairs;
* :mod:`~flowdir.video.results` — per-pair results, their rows and the clip summary;
* :mod:`~flowdir.video.annotate` — the annotated-video writer;
* :mod:`~flowdir.video.memory` — :func:`keep_freed_memory`, a process-wide allocator setting.
"""

from __future__ import annotations

# Besides __all__, the names other code imports from here (explicit re-exports): the
# row and event schemas, the image suffixes, the source classes and the temporal state.
from .memory import keep_freed_memory as keep_freed_memory
from .options import AnalysisOptions, OptionError
from .pipeline import STATS_SAMPLES as STATS_SAMPLES
from .pipeline import ProgressFn as ProgressFn
from .pipeline import analyze_video, replay, track
from .results import EVENT_COLUMNS as EVENT_COLUMNS
from .results import ROW_COLUMNS as ROW_COLUMNS
from .results import PairResult, VideoResult, summarize
from .sources import IMAGE_EXTENSIONS as IMAGE_EXTENSIONS
from .sources import CameraSource as CameraSource
from .sources import Frame, SourceInfo, StreamProblem, open_source
from .sources import ImageSequenceSource as ImageSequenceSource
from .sources import VideoFileSource as VideoFileSource
from .temporal import AlertTracker, Expectation, parse_expect
from .temporal import Event as Event
from .temporal import Temporal as Temporal

__all__ = [
    "AlertTracker",
    "AnalysisOptions",
    "Expectation",
    "Frame",
    "OptionError",
    "PairResult",
    "SourceInfo",
    "StreamProblem",
    "VideoResult",
    "analyze_video",
    "open_source",
    "parse_expect",
    "replay",
    "summarize",
    "track",
]
