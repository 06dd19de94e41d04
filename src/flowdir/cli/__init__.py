"""The ``flowdir`` command line: parse, call the library, format. Nothing else.

``common`` holds the click group ``cli``, what the commands share and ``main``; each other
module holds one command (``calc``, ``pair``, ``video``, ``batch``, ``serve``, ``methods``,
``bench``) and registers it on ``cli`` when imported, which is why they are all imported here.
"""

from __future__ import annotations

from . import batch, bench, calc, methods, pair, serve, video  # noqa: F401  (they register)
from .common import cli, main

__all__ = ["cli", "main"]
