"""Accuracy and speed of every registered method, as ``flowdir methods`` shows them.

Written by ``bench/accuracy.py --write-measured``; do not edit by hand.
"""

MEASURED_COMMAND = "python bench/accuracy.py --write-measured"
MEASURED_NOTE = (
    "2026-12-14, x86_64 2 cores, OpenCV 5.1.0; raw baselines in the same run: "
    "dis-fast 6.2 ms, dis-medium 23.5 ms, deepflow 696.6 ms"
)

#: name -> (mean EPE px, mean AE °, median ms per pair) on the 8 Middlebury pairs
MEASURED: dict[str, tuple[float, float, float]] = {
    "fast": (0.528, 6.31, 7.5),
    "balanced": (0.442, 5.03, 29.4),
    "accurate": (0.255, 2.95, 1446.7),
    "dis-ultrafast": (0.879, 11.00, 3.1),
    "dis-fast": (0.750, 9.30, 6.2),
    "dis-medium": (0.604, 6.80, 23.5),
    "farneback": (1.206, 14.50, 66.4),
    "lucas-kanade": (1.069, 11.76, 75.4),
    "tvl1": (0.923, 5.64, 4362.4),
    "deepflow": (0.295, 3.49, 696.6),
    "pcaflow": (0.618, 7.31, 195.6),
    "rlof": (0.689, 8.21, 617.4),
    "horn-schunck": (0.418, 5.13, 325.3),
}
