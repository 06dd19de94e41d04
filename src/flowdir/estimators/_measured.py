"""Accuracy and speed of every registered method, as ``flowdir methods`` shows them.

Written by ``bench/accuracy.py --write-measured``; do not edit by hand.
"""

MEASURED_COMMAND = "python bench/accuracy.py --write-measured"
MEASURED_NOTE = (
    "2026-12-14, x86_64 2 cores, OpenCV 5.1.0; raw baselines in the same run: "
    "dis-fast 6.4 ms, dis-medium 23.7 ms, deepflow 717.8 ms"
)

#: name -> (mean EPE px, mean AE °, median ms per pair) on the 8 Middlebury pairs
MEASURED: dict[str, tuple[float, float, float]] = {
    "fast": (0.518, 6.20, 7.3),
    "balanced": (0.375, 4.32, 32.7),
    "accurate": (0.248, 2.86, 1401.4),
    "dis-ultrafast": (0.879, 11.00, 3.2),
    "dis-fast": (0.750, 9.30, 6.4),
    "dis-medium": (0.604, 6.80, 23.7),
    "farneback": (1.206, 14.50, 70.4),
    "lucas-kanade": (1.069, 11.76, 76.6),
    "tvl1": (0.923, 5.64, 4389.6),
    "deepflow": (0.295, 3.49, 717.8),
    "pcaflow": (0.618, 7.31, 198.3),
    "rlof": (0.689, 8.21, 651.2),
    "horn-schunck": (0.418, 5.13, 326.6),
}

#: name -> largest whole-frame shift (px) of a 640×480 texture found with
#: mean EPE < 0.5 px (bench/accuracy.py's reach: shifts along (1, -0.4), stopping at the
#: first failure; measured 2026-12-15, while the times above are the 2026-12-14 quiet run)
MEASURED_REACH: dict[str, float] = {
    "fast": 64,
    "balanced": 64,
    "accurate": 64,
}
