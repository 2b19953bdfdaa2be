"""Draws docs/bench.png, the picture of the bench in README.md and the docs' index:
``python docs/_ext/bench_diagram.py``."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402


def box(ax, x: float, y: float, w: float, h: float, title: str, lines: list[str], color: str) -> None:
    ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.02,rounding_size=0.08", fc=color, ec="#333"))
    ax.text(x + w / 2, y + h - 0.22, title, ha="center", va="top", fontsize=11, weight="bold")
    for i, line in enumerate(lines):
        ax.text(x + w / 2, y + h - 0.62 - 0.3 * i, line, ha="center", va="top", fontsize=8.5)


def arrow(ax, x0: float, x1: float, y: float, label: str) -> None:
    ax.add_patch(FancyArrowPatch((x0, y), (x1, y), arrowstyle="-|>", mutation_scale=14, lw=1.4, color="#333"))
    ax.text((x0 + x1) / 2, y + 0.08, label, ha="center", va="bottom", fontsize=8)


def main() -> None:
    fig, ax = plt.subplots(figsize=(9.0, 2.6), dpi=110)
    ax.set_xlim(0, 10.8)
    ax.set_ylim(0, 2.6)
    ax.axis("off")
    box(ax, 0.1, 0.3, 2.6, 2.0, "controller",
        ["flexrt run: fixed-rate loop", "observer + control law", "watchdogs, records"], "#dbe9f6")
    ax.add_patch(FancyBboxPatch((4.5, 0.55), 2.2, 1.5, boxstyle="round,pad=0.02,rounding_size=0.3", fc="#f3f3f3",
                                ec="#333", ls="--"))
    ax.text(5.6, 1.7, "CAN bus", ha="center", fontsize=11, weight="bold")
    ax.text(5.6, 1.3, "vcan0, can0, or the", ha="center", fontsize=8)
    ax.text(5.6, 1.0, "embedded loopback hub", ha="center", fontsize=8)
    box(ax, 7.7, 0.3, 3.0, 2.0, "emulated drive + arm", ["CiA 402 drive (its EDS)", "flexible-joint plant",
                                                          "or: your real drive"], "#e3f2df")
    arrow(ax, 2.8, 4.45, 1.75, "SYNC, RPDO1 torque")
    arrow(ax, 4.45, 2.8, 0.85, "")
    ax.text(3.62, 0.77, "TPDO angle, status", ha="center", va="top", fontsize=8)
    arrow(ax, 6.75, 7.65, 1.75, "")
    arrow(ax, 7.65, 6.75, 0.85, "")
    fig.savefig(Path(__file__).resolve().parents[1] / "bench.png", bbox_inches="tight")


if __name__ == "__main__":
    main()
