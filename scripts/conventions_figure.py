"""Draw docs/conventions.png: every reference's 0° and positive turn on screen axes.

The arrows are placed with flowdir.motion.unit_vector, so the picture shows what
the code does, not what someone believed it does.

Run:  .venv/bin/python scripts/conventions_figure.py [out.png]
"""

from __future__ import annotations

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import FancyArrowPatch

from flowdir import motion


def panel(ax, name: str) -> None:
    ref = motion.REFERENCES[name]
    ax.set_xlim(-1.45, 1.45)
    ax.set_ylim(1.45, -1.45)  # image axes: y grows downwards, as on screen
    ax.set_aspect("equal")
    ax.axhline(0, color="0.85", lw=0.8)
    ax.axvline(0, color="0.85", lw=0.8)
    ax.set_xticks([])
    ax.set_yticks([])
    for deg, colour, label in ((0, "tab:red", "0°"), (90, "tab:blue", "+90°")):
        ux, uy = motion.unit_vector(deg, reference=name)  # image axes (y down)
        ax.annotate(
            "",
            xy=(ux, uy),
            xytext=(0, 0),
            arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 2},
        )
        ax.text(
            1.22 * ux,
            1.22 * uy,
            label,
            color=colour,
            ha="center",
            va="center",
            fontsize=10,
            weight="bold",
        )
    # the positive turn: an arc from 0° towards +90°
    pts = np.array([motion.unit_vector(a, reference=name) for a in np.linspace(12, 78, 20)])
    arc = FancyArrowPatch(
        tuple(0.62 * pts[0]),
        tuple(0.62 * pts[-1]),
        connectionstyle=f"arc3,rad={-0.4 if ref.turn == 'ccw' else 0.4}",
        arrowstyle="-|>",
        mutation_scale=12,
        color="0.3",
        lw=1.3,
    )
    ax.add_patch(arc)
    turn = "counter-clockwise" if ref.turn == "ccw" else "clockwise"
    ax.set_title(f"{name}", fontsize=11, weight="bold", pad=16)
    ax.text(
        0.5,
        1.02,
        f"0° = {ref.zero}, + turns {turn}",
        transform=ax.transAxes,
        ha="center",
        va="bottom",
        fontsize=8.5,
    )


def main(out: str = "docs/conventions.png") -> None:
    names = list(motion.REFERENCES)
    fig, axes = plt.subplots(2, 4, figsize=(11, 7.2))
    for ax, name in zip(axes.flat, names, strict=True):
        panel(ax, name)
    fig.suptitle(
        "flowdir references on screen axes (x → right, y ↓ down, as in images).\n"
        "right-ccw is the default; up-cw is a compass bearing; right-cw is OpenCV's "
        "cartToPolar on image coordinates.",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.91), h_pad=2.5)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(*sys.argv[1:])
