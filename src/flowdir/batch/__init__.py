"""Many videos, and long videos in time chunks, analysed on a Dask cluster.

:func:`run` finds the inputs (files, folders, globs, manifest CSVs), gives each a
stable id, and hands the work to ``dask.distributed``: a ``LocalCluster`` with one
single-threaded worker process per core by default, or an existing cluster by its
scheduler address. Dask does all the scheduling, retries and rescheduling; this
module only makes every task idempotent:

* a **chunk task** analyses the pairs whose first frame lies in ``[start, end)`` of
  one video (:func:`flowdir.video.analyze_video` with ``start``/``end``) and writes
  them to ``_work/<video>/<plan>/chunk-NNNNN.parquet`` under a temporary name, then
  renames it; if that file is already there it just reads back its size;
* a **finish task** stitches a video's chunks in order (renumbering ``pair`` and
  recomputing smoothing, alerts and events with :func:`flowdir.video.replay`, so the
  result equals one pass), then writes ``rows/``, ``events/``, ``objects/``,
  ``counts/`` and last
  ``summary/video=<id>/part-0.parquet``, each atomically. The summary file is the
  video's completion marker: a video whose summary says ``ok`` with the same
  options fingerprint is skipped by the next run.

A worker that dies mid-task costs a retry of that task (Dask reschedules it; the
same inputs give the same file names), and a run stopped by Ctrl-C or a crash
resumes where it was: finished videos are skipped, finished chunks reused.

The dataset (see docs/batch.md)::

    OUT/rows/video=<id>/part-0.parquet      per-pair rows: path + ROW_COLUMNS
    OUT/events/video=<id>/part-0.parquet    alerts: EVENT_COLUMNS
    OUT/objects/video=<id>/part-0.parquet   tracks per pair: path + OBJECT_COLUMNS (objects on)
    OUT/counts/video=<id>/part-0.parquet    line counts per time bin: COUNT_COLUMNS (--line)
    OUT/summary/video=<id>/part-0.parquet   one row: SUMMARY_COLUMNS
    OUT/_work/…                             chunks in progress (removed when done)

A video with objects on (the default) or counting lines runs as one chunk: tracks
cannot span chunks (:func:`flowdir.batch.plan.one_pass`). Read a table with :func:`read`
(or ``pyarrow.dataset`` with hive partitioning).
"""

from __future__ import annotations

from .inputs import MANIFEST_COLUMNS, VIDEO_EXTENSIONS, find_inputs, video_id
from .inputs import read_manifest as read_manifest  # public, not in __all__ (as before)
from .plan import Job
from .runner import BatchResult, Progress, run
from .store import SUMMARY_COLUMNS, read
from .tasks import TOPIC

__all__ = [
    "MANIFEST_COLUMNS",
    "SUMMARY_COLUMNS",
    "TOPIC",
    "VIDEO_EXTENSIONS",
    "BatchResult",
    "Job",
    "Progress",
    "find_inputs",
    "read",
    "run",
    "video_id",
]
