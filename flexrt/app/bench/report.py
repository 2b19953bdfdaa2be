"""The bench's run folder: the bench trace (controller records + true plant from the emulator), its metrics,
the offline simulation of the same config beside it, their difference, the sim-style plots and timing.png.

Alignment: every control cycle sends one SYNC and the emulator records one row per SYNC; the first control
sample (k = 0) is the SYNC at which the drive released its brake (plant time 0). So the i-th control row and
the i-th released plant row belong to the same SYNC.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from flexrt.config import RunConfig
from flexrt.model.build import make_plant, make_reference, nominal_params
from flexrt.model.plant import Plant
from flexrt.sim import plots, runfolder
from flexrt.sim.closed_loop import TRACE_FIELDS, Trace, simulate, true_disturbances
from flexrt.sim.metrics import trace_metrics


def bench_trace(cfg: RunConfig, name: str, records_path: Path, plant_path: Path) -> Trace:
    """The bench run as a :class:`Trace` (true states from the emulator, estimates from the controller)."""
    with np.load(records_path) as r:
        ctl = r["k"] >= 0
        y, u, xh, dhat = r["y"][ctl], r["u"][ctl], r["xhat"][ctl], r["dhat"][ctl]
        meta = json.loads(str(r["meta"])) if "meta" in r.files else {}
    plant = make_plant(cfg)
    with np.load(plant_path) as p:
        released = np.isfinite(p["t"])
        tp, x, tau = p["t"][released], p["x"][released], p["tau"][released]
        modes = p["modes"][released] if "modes" in p.files else None
    n = min(len(y), len(tp))
    ref = make_reference(cfg, float(y[0]) if len(y) else None)  # shifted to the first sample, as the step's (issue 8)
    state = _full_states(plant, x, modes)
    nominal = nominal_params(cfg)
    ratio = nominal.I / nominal.J
    data = {f: np.full(n, np.nan) for f in TRACE_FIELDS}
    data["t"][:] = tp[:n]
    data["y"][:] = y[:n]
    data["q1"][:], data["dq1"][:], data["q2"][:], data["dq2"][:] = x[:n].T
    for i in range(4):
        data[f"xh{i + 1}"][:] = xh[:n, i]
    data["u"][:] = u[:n]
    data["d_lumped_hat"][:] = dhat[:n]
    for i in range(n):
        t = float(tp[i])
        data["r"][i] = ref(t)[0]
        d1, d2 = true_disturbances(plant, nominal, state(i), t, float(tau[i]))
        data["d_lumped"][i] = d2 + ratio * d1
    tr = Trace(name, cfg.controllers[name].kind, data, n)
    if meta.get("diverged_at") is not None:  # the controller stopped on its divergence check
        tr.diverged, tr.diverged_at = True, float(meta["diverged_at"])
    return tr


def _full_states(plant: Plant, x: np.ndarray, modes: np.ndarray | None) -> Callable[[int], tuple[float, ...]]:
    """Row i's whole true-plant state: the recorded (q1, dq1, q2, dq2), then the modes' states (``plant.drive_train``,
    ``plant.link_mode``) the emulator recorded beside them. A record without them (written before the field) gets
    each mode at rest on its inertia (:meth:`Plant.initial`): its true disturbance is then approximate."""
    extra = plant.n_states - 4
    if extra == 0:
        return lambda i: tuple(float(v) for v in x[i])
    if modes is not None and np.isfinite(modes[:, :extra]).all():
        return lambda i: (*(float(v) for v in x[i]), *(float(v) for v in modes[i, :extra]))
    return lambda i: plant.initial(tuple(float(v) for v in x[i]))


def _common_window(cfg: RunConfig, duration: float) -> tuple[float, float]:
    w0, w1 = cfg.metrics.window
    return (min(w0, 0.5 * duration), min(w1, duration))


def finish_bench_folder(cfg: RunConfig, out: Path, records_path: Path, plant_path: Path, duration: float,
                        plots_on: bool = True) -> dict[str, Any]:
    """Write trace, metrics.json (bench, offline, comparison) and plots; returns the comparison."""
    name = cfg.hil_controller()
    bench = bench_trace(cfg, name, records_path, plant_path)
    span = float(bench["t"][-1]) if bench.n else 0.0
    window = _common_window(cfg, min(duration, span) if span > 0 else duration)
    offline = simulate(cfg, name, duration=max(span, cfg.period) + cfg.period)
    offline.name = f"{name}_offline"
    m_bench = trace_metrics(bench, window)
    m_off = trace_metrics(offline, window)
    n = min(bench.n, offline.n)
    cmp: dict[str, Any] = {"controller": name, "window": list(window), "samples_compared": n,
                           "rms_e1_bench": m_bench["rms_e1"], "rms_e1_offline": m_off["rms_e1"],
                           "bench_diverged_at": bench.diverged_at, "offline_diverged_at": offline.diverged_at}
    if m_bench["rms_e1"] is not None and m_off["rms_e1"] is not None:
        cmp["rms_e1_difference"] = m_bench["rms_e1"] - m_off["rms_e1"]
        cmp["rms_e1_relative_difference"] = cmp["rms_e1_difference"] / m_off["rms_e1"]
    if n:
        dy = np.abs(bench["y"][:n] - offline["y"][:n])
        du = np.abs(bench["u"][:n] - offline["u"][:n])
        cmp["max_abs_y_difference"] = float(np.nanmax(dy))
        cmp["max_abs_u_difference"] = float(np.nanmax(du))
        cmp["identical"] = bool(np.array_equal(bench["y"][:n], offline["y"][:n])
                                and np.array_equal(bench["u"][:n], offline["u"][:n]))
    runfolder.write_traces(out, [bench, offline])
    if plots_on:
        plots.plot_all([bench, offline], out)
    metrics = {"window": list(window), "controllers": {name: m_bench}, "offline": {name: m_off},
               "comparison": cmp}
    runfolder.write_json(out / "metrics.json", metrics)
    return cmp


def describe(cmp: dict[str, Any]) -> str:
    """One line for the console."""
    b, o = cmp.get("rms_e1_bench"), cmp.get("rms_e1_offline")
    db, do = cmp.get("bench_diverged_at"), cmp.get("offline_diverged_at")
    if db is not None or do is not None:
        def when(t: float | None) -> str:
            return "did not diverge" if t is None else f"diverged at {t:.3f} s"
        return f"bench vs offline: the bench {when(db)} (stopped with torque 0), the offline simulation {when(do)}"
    if b is None or o is None or (isinstance(b, float) and math.isnan(b)):
        return "bench vs offline: no comparison (the bench run diverged or was too short)"
    rel = cmp.get("rms_e1_relative_difference", float("nan"))
    same = " (sample for sample identical)" if cmp.get("identical") else ""
    return (f"RMS e1 bench {1e3 * b:.3f} mrad, offline {1e3 * o:.3f} mrad, difference {100 * rel:+.1f} %{same} "
            f"over t in [{cmp['window'][0]:g}, {cmp['window'][1]:g}] s")


def plot_timing(records_path: Path, png: Path) -> None:
    """Histograms of wake lateness and sample-to-command latency over the control cycles (Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with np.load(records_path) as r:
        ctl = r["k"] >= 0
        series = [("wake lateness", r["wake_lateness_us"][ctl]), ("sample to command", r["sample_to_command_us"][ctl])]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, (name, v) in zip(axes, series, strict=True):
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=100, log=True, color="tab:blue")
            for q, style in ((50, "--"), (99, "-"), (99.9, ":")):
                x = float(np.percentile(v, q))
                ax.axvline(x, color="tab:red", linestyle=style, label=f"p{q:g} = {x:.0f} us")
            ax.legend()
        ax.set_title(f"{name} ({v.size} cycles)")
        ax.set_xlabel("us")
        ax.set_ylabel("cycles")
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)
