"""Accuracy and speed of every registered method, as ``flowdir methods`` shows them.

Written by ``bench/accuracy.py --write-measured``; do not edit by hand.
"""

MEASURED_COMMAND = "python bench/accuracy.py --write-measured"
MEASURED_NOTE = (
    "2026-12-14, x86_64 2 cores, OpenCV 5.1.0; raw baselines in the same run: "
    "dis-fast 6.8 ms, dis-medium 23.8 ms, deepflow 730.7 ms"
)

#: name -> (mean EPE px, mean AE °, median ms per pair) on the 8 Middlebury pairs
MEASURED: dict[str, tuple[float, float, float]] = {
    "fast": (0.518, 6.20, 7.7),
    "balanced": (0.442, 5.03, 29.5),
    "accurate": (0.255, 2.95, 1468.0),
    "dis-ultrafast": (0.879, 11.00, 3.1),
    "dis-fast": (0.750, 9.30, 6.8),
    "dis-medium": (0.604, 6.80, 23.8),
    "farneback": (1.206, 14.50, 69.4),
    "lucas-kanade": (1.069, 11.76, 74.6),
    "tvl1": (0.923, 5.64, 4431.6),
    "deepflow": (0.295, 3.49, 730.7),
    "pcaflow": (0.618, 7.31, 199.5),
    "rlof": (0.689, 8.21, 635.7),
    "horn-schunck": (0.418, 5.13, 328.0),
}
