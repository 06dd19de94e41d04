"""Accuracy and speed of every registered method, as ``flowdir methods`` shows them.

Written by ``bench/accuracy.py --write-measured``; do not edit by hand.
"""

MEASURED_COMMAND = "python bench/accuracy.py --repeat 5 --write-measured"
MEASURED_NOTE = "not measured yet"

#: name -> (mean EPE px, mean AE °, median ms per pair)
MEASURED: dict[str, tuple[float, float, float]] = {}
