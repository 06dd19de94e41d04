"""Moving objects from dense flow: segmentation, tracks, directional counting lines.

* :mod:`.segment` — :func:`segment` groups moving pixels into :class:`MovingObject` s.
* :mod:`.tracks` — :class:`Tracker` (Kalman + Hungarian) makes :class:`Track` s.
* :mod:`.lines` — :class:`CountingLine`, :class:`LineCounter`: crossings each way, flux.
* :mod:`.synthetic` — scenes with exact truth for tests and benchmarks.

Image axes throughout: x right, y **down**, px; speeds px/s; directions in the
chosen reference of :mod:`flowdir.motion`.
"""

from .lines import CountingLine, Crossing, LineCounter
from .segment import MovingObject, segment
from .tracks import Track, Tracker

__all__ = ["CountingLine", "Crossing", "LineCounter", "MovingObject", "Track", "Tracker", "segment"]
