"""Accuracy and speed of every registered method, as ``flowdir methods`` shows them.

Written by ``bench/accuracy.py --write-measured``; do not edit by hand.
"""

MEASURED_COMMAND = "python bench/accuracy.py --write-measured --no-synthetic --repeat 3"
MEASURED_NOTE = (
    "2026-12-18, x86_64 2 cores, OpenCV 5.1.0; raw baselines in the same run: "
    "dis-fast 6.2 ms, dis-medium 21.1 ms, deepflow 670.6 ms"
)

#: name -> (mean EPE px, mean AE °, median ms per pair) on the 8 Middlebury pairs
MEASURED: dict[str, tuple[float, float, float]] = {
    "fast": (0.518, 6.20, 6.4),
    "balanced": (0.375, 4.32, 29.5),
    "accurate": (0.248, 2.86, 1310.5),
    "dis-ultrafast": (0.879, 11.00, 3.2),
    "dis-fast": (0.750, 9.30, 6.2),
    "dis-medium": (0.604, 6.80, 21.1),
    "farneback": (1.206, 14.50, 53.2),
    "lucas-kanade": (1.069, 11.76, 64.6),
    "tvl1": (0.923, 5.64, 3198.4),
    "deepflow": (0.295, 3.49, 670.6),
    "pcaflow": (0.618, 7.31, 137.3),
    "rlof": (0.689, 8.21, 448.1),
    "horn-schunck": (0.418, 5.13, 326.9),
}

#: name -> largest whole-frame shift (px) of a 640×480 texture found with
#: mean EPE < 0.5 px in all 8 directions tried (bench/accuracy.py's reach)
MEASURED_REACH: dict[str, float] = {
    "fast": 160,
    "balanced": 160,
    "accurate": 160,
}
