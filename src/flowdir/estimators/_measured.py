"""Accuracy and speed of every registered method, as ``flowdir methods`` shows them.

Written by ``bench/accuracy.py --write-measured``; do not edit by hand.
"""

MEASURED_COMMAND = "python bench/accuracy.py --repeat 3 --write-measured"
MEASURED_NOTE = (
    "2026-12-14, x86_64 2 cores, OpenCV 5.1.0; raw baselines in the same run: "
    "dis-fast 5.7 ms, dis-medium 22.0 ms, deepflow 684.5 ms"
)

#: name -> (mean EPE px, mean AE °, median ms per pair) on the 8 Middlebury pairs
MEASURED: dict[str, tuple[float, float, float]] = {
    "fast": (0.619, 7.56, 6.4),
    "balanced": (0.442, 5.03, 27.9),
    "accurate": (0.255, 2.95, 1390.4),
    "dis-ultrafast": (0.879, 11.00, 2.9),
    "dis-fast": (0.750, 9.30, 5.7),
    "dis-medium": (0.604, 6.80, 22.0),
    "farneback": (1.206, 14.50, 67.1),
    "lucas-kanade": (1.069, 11.76, 72.2),
    "tvl1": (0.923, 5.64, 4179.4),
    "deepflow": (0.295, 3.49, 684.5),
    "pcaflow": (0.618, 7.31, 188.9),
    "rlof": (0.689, 8.21, 593.5),
    "horn-schunck": (0.418, 5.13, 322.4),
}
