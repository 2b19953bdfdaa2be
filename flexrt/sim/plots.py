"""PNG plots matching the paper's figures 3-6, and the Monte Carlo histogram (matplotlib, Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flexrt.sim.closed_loop import Trace  # noqa: E402


def _finish(fig: plt.Figure, path: Path) -> Path:
    # fixed margins in inches, not tight_layout: it measured every text for ~0.1 s of CPU a figure, a tenth of the
    # nominal run's plotting (flexrt sim; benchmarks/bench_sim_mc.py --phases)
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=0.95 / w, right=1 - 0.2 / w, bottom=0.55 / h, top=1 - 0.4 / h, hspace=0.12)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_tracking(traces: list[Trace], path: Path) -> Path:
    """Fig. 3: reference and link angle, and the tracking error."""
    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    if traces:
        a.plot(traces[0]["t"], traces[0]["r"], "k--", lw=1.2, label="reference x1d")
    for tr in traces:
        a.plot(tr["t"], tr["q1"], lw=1, label=f"{tr.name} q1")
        b.plot(tr["t"], 1e3 * (tr["q1"] - tr["r"]), lw=1, label=tr.name)
    a.set_ylabel("link angle [rad]")
    b.set_ylabel("e1 [mrad]")
    b.set_xlabel("t [s]")
    a.legend(loc="upper right", fontsize=8)
    b.legend(loc="upper right", fontsize=8)
    b.set_ylim(*_robust_limits([1e3 * (tr["q1"] - tr["r"]) for tr in traces]))
    a.set_title("Tracking (paper Fig. 3)")
    return _finish(fig, path)


def plot_control(traces: list[Trace], path: Path) -> Path:
    """Fig. 4: the torque command."""
    fig, ax = plt.subplots(figsize=(9, 4))
    for tr in traces:
        ax.plot(tr["t"], tr["u"], lw=0.8, label=tr.name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("motor torque [N m]")
    ax.set_ylim(*_robust_limits([tr["u"] for tr in traces]))
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Control input (paper Fig. 4)")
    return _finish(fig, path)


def plot_states(traces: list[Trace], path: Path) -> Path:
    """Fig. 5: true states and observer estimates."""
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    labels = [("q1", "xh1", "q1 [rad]"), ("dq1", "xh2", "dq1 [rad/s]"), ("q2", "xh3", "q2 [rad]"),
              ("dq2", "xh4", "dq2 [rad/s]")]
    for ax, (true, est, lab) in zip(axes, labels, strict=True):
        if traces:
            ax.plot(traces[0]["t"], traces[0][true], "k", lw=1.2, label=f"{traces[0].name} true")
        for tr in traces:
            ax.plot(tr["t"], tr[est], "--", lw=0.9, label=f"{tr.name} estimate")
        ax.set_ylabel(lab)
        ax.set_ylim(*_robust_limits([tr[true] for tr in traces]))
    axes[0].legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title("States and estimates (paper Fig. 5)")
    return _finish(fig, path)


def plot_disturbance(traces: list[Trace], path: Path) -> Path:
    """Fig. 6, as observable: the lumped disturbance d2 + (I/J) d1 and its estimate."""
    fig, ax = plt.subplots(figsize=(9, 4))
    if traces:
        ax.plot(traces[0]["t"], traces[0]["d_lumped"], "k", lw=1.2, label="true d2 + (I/J) d1")
    for tr in traces:
        ax.plot(tr["t"], tr["d_lumped_hat"], "--", lw=0.9, label=f"{tr.name} estimate")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("lumped disturbance [rad/s^2]")
    ax.set_ylim(*_robust_limits([tr["d_lumped"] for tr in traces]))
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("Lumped disturbance and estimate (paper Fig. 6; d1, d2 are not separately observable)")
    return _finish(fig, path)


def plot_monte_carlo(rms: dict[str, np.ndarray], path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4))
    for name, r in rms.items():
        ok = r[np.isfinite(r)]
        if ok.size:
            ax.hist(1e3 * ok, bins=30, alpha=0.6, label=f"{name} ({ok.size}/{r.size} stable)")
    ax.set_xlabel("RMS e1 [mrad]")
    ax.set_ylabel("plants")
    ax.set_xscale("log")
    ax.legend(fontsize=8)
    ax.set_title("Monte Carlo over true plants")
    return _finish(fig, path)


def _robust_limits(series: list[np.ndarray]) -> tuple[float, float]:
    """y-limits from the 0.5-99.5 % range, so one diverging sample does not flatten the plot."""
    vals = np.concatenate([s[np.isfinite(s)] for s in series]) if series else np.zeros(1)
    if vals.size == 0:
        return (-1.0, 1.0)
    lo, hi = np.percentile(vals, [0.5, 99.5])
    pad = 0.1 * (hi - lo) if hi > lo else 1.0
    return (float(lo - pad), float(hi + pad))


def plot_all(traces: list[Trace], out: Path) -> list[Path]:
    return [
        plot_tracking(traces, out / "fig3_tracking.png"),
        plot_control(traces, out / "fig4_control.png"),
        plot_states(traces, out / "fig5_states.png"),
        plot_disturbance(traces, out / "fig6_disturbance.png"),
    ]
