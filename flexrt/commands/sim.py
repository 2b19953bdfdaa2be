"""``flexrt sim CONFIG``: every configured controller on the same true plant, side by side."""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flexrt.commands.outdir import run_folder, writing_to
from flexrt.config import RunConfig, load_config
from flexrt.config.overrides import check_flag

if TYPE_CHECKING:
    import numpy as np


def register(sub: Any) -> None:
    p = sub.add_parser("sim", help="offline closed-loop simulation of every controller in CONFIG")
    p.add_argument("config", help="run configuration (YAML)")
    p.add_argument("--out", type=Path, help="run folder (default runs/<name>-sim-<time>)")
    p.add_argument("--monte-carlo", type=int, metavar="N", help="also draw N true plants and report robustness")
    p.add_argument("--spread", type=float, default=0.15, help="Monte Carlo: relative spread of I, J, K, MgL")
    p.add_argument("--seed", type=int, default=1, help="Monte Carlo: random seed")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    check_flag(args.monte_carlo, "[1, 100000] plants", "--monte-carlo")
    check_flag(args.spread, "[0, 0.9)", "--spread")
    check_flag(args.seed, "[0, 4294967295]", "--seed")
    from flexrt.sim import runfolder  # the simulation's modules once the input is valid (commands/__init__.py)

    out = args.out or runfolder.default_out_dir(cfg, "sim")
    with run_folder(out, "--out" if args.out else "run folder"), writing_to(out):
        return _simulate(args, cfg, out)


def _simulate(args: argparse.Namespace, cfg: RunConfig, out: Path) -> int:
    from flexrt.sim import runfolder

    runfolder.prepare(out, cfg)
    # the Monte Carlo's compiled plants run in threads of their own (GIL released) from the start, while this
    # thread runs the nominal simulations and writes their traces and plots: the cores stay busy throughout
    mc = _MonteCarlo(cfg, args) if args.monte_carlo else None
    try:
        return _outputs(args, cfg, out, mc)
    finally:
        if mc is not None:
            mc.cancel.set()  # an interruption or error: no plants left to wait for (done: no effect)


def _outputs(args: argparse.Namespace, cfg: RunConfig, out: Path, mc: _MonteCarlo | None) -> int:
    from flexrt.sim import runfolder
    from flexrt.sim.closed_loop import simulate
    from flexrt.sim.instability import drive_clamp
    from flexrt.sim.metrics import trace_metrics

    t0 = time.perf_counter()
    traces = [simulate(cfg, name) for name in cfg.controllers]
    metrics: dict[str, Any] = {"config": str(args.config), "window": list(cfg.metrics.window),
                               "controllers": {tr.name: trace_metrics(tr, cfg.metrics.window, drive_clamp(cfg))
                                               for tr in traces}}
    print(f"flexrt sim: {cfg.name}, {len(traces)} controllers, {cfg.duration:g} s at {cfg.rate_hz:g} Hz "
          f"({time.perf_counter() - t0:.1f} s)")
    print(runfolder.comparison_table(metrics["controllers"]), flush=True)
    runfolder.write_traces(out, traces)
    _write_mcap(cfg, out, traces)
    if not args.no_plots:
        from flexrt.sim import plots

        plots.plot_all(traces, out)
    if mc is not None:
        summary, rms = mc.result()
        metrics["monte_carlo"] = summary
        print(f"monte carlo: {args.monte_carlo} plants, +/-{100 * args.spread:g} %, seed {args.seed} "
              f"({summary['wall_time_s']:.1f} s)")
        for name, s in summary["controllers"].items():
            r = s["rms_e1"]
            pr = " ".join(f"{k} {1e3 * v:.3f}" if v is not None else f"{k} -" for k, v in r.items())
            print(f"  {name:<14} stable {100 * s['fraction_stable']:.1f} % (diverged {s['diverged']}, unstable "
                  f"{s['unstable']})  RMS e1 [mrad]: {pr}")
        if not args.no_plots:
            from flexrt.sim import plots

            plots.plot_monte_carlo(rms, out / "monte_carlo.png")
    runfolder.write_json(out / "metrics.json", metrics)
    print(f"run folder: {out}")
    return 0


def _write_mcap(cfg: RunConfig, out: Path, traces: list[Any]) -> None:
    """run.mcap of the simulation: one channel ``/sim/<controller>`` of its samples, beside a bench's recording."""
    import numpy as np

    from flexrt.recording import mcaprun
    from flexrt.recording.recorder import run_metadata
    from flexrt.sim.closed_loop import TRACE_DOCS, TRACE_FIELDS

    row = np.dtype([(f, "<f8") for f in TRACE_FIELDS])
    config = out / "config.yaml"
    writer = mcaprun.RunWriter(out / mcaprun.FILE, run_metadata(out), config.read_text() if config.exists() else None)
    try:
        for tr in traces:
            rows = np.zeros(tr.n, row)
            for f in TRACE_FIELDS:
                rows[f] = tr[f]
            ch = writer.channel(f"/sim/{tr.name}", row, TRACE_DOCS, {"period": cfg.period, "controller": tr.name,
                                                                      "diverged_at": tr.diverged_at},
                                "flexrt_msgs/msg/SimSample")
            writer.write(ch, rows, np.round(rows["t"] * 1e9).astype(np.int64))
    finally:
        writer.close()


class _MonteCarlo:
    """``run_monte_carlo`` in a thread of its own, started at once; :meth:`result` waits for it, with a progress
    bar (drawn by the waiting thread, so that it never cuts into the nominal run's output) for what is left."""

    def __init__(self, cfg: RunConfig, args: argparse.Namespace) -> None:
        from flexrt.sim.montecarlo import run_monte_carlo

        self.total = args.monte_carlo * len(cfg.controllers)
        self.desc = f"monte carlo {args.monte_carlo} plants x {len(cfg.controllers)} controllers"
        self.done = 0
        self._lock = threading.Lock()
        self._outcome: tuple[dict[str, Any], dict[str, np.ndarray]] | BaseException | None = None
        self._t0 = time.perf_counter()
        self.cancel = threading.Event()

        def work() -> None:
            try:
                summary, rms, _ = run_monte_carlo(cfg, args.monte_carlo, args.spread, args.seed, progress=self._add,
                                                 cancel=self.cancel)
                summary["wall_time_s"] = time.perf_counter() - self._t0
                self._outcome = (summary, rms)
            except BaseException as e:  # re-raised by result(), in the main thread
                self._outcome = e

        self._thread = threading.Thread(target=work, name="monte-carlo", daemon=True)
        self._thread.start()

    def _add(self, plants: int) -> None:
        with self._lock:
            self.done += plants

    def result(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        if self._thread.is_alive():
            from tqdm import tqdm

            with tqdm(total=self.total, desc=self.desc, unit="plant", leave=False) as bar:
                while self._thread.is_alive():
                    self._thread.join(0.1)
                    bar.update(self.done - bar.n)
        self._thread.join()
        outcome = self._outcome
        if isinstance(outcome, BaseException):
            raise outcome
        assert outcome is not None
        return outcome
