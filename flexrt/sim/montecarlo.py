"""Monte Carlo over true plants: uniform in +/- spread on I, J, K, MgL, all plants of a controller at once.

Each controller's N plants run as one compiled batch (:mod:`flexrt.sim.compiled`, as
:func:`~flexrt.sim.closed_loop.simulate_batch` runs them: the same ControlStep and Plant code, traced and
compiled); the plants of all controllers are spread over the cores in slices from one queue of threads.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from flexrt.config import RunConfig
from flexrt.sim.closed_loop import BatchResult, batch_params, batch_result, simulate_batch
from flexrt.sim.compiled import Batch, prepare, run_batches
from flexrt.sim.instability import drive_clamp, judge
from flexrt.sim.metrics import batch_rms_e1
from flexrt.sim.tracing import TraceTooLong


def draw_factors(n: int, spread: float, seed: int) -> np.ndarray:
    """(n, 4) relative deviations of I, J, K, MgL, uniform in [-spread, spread]."""
    return np.random.default_rng(seed).uniform(-spread, spread, size=(n, 4))


def run_monte_carlo(cfg: RunConfig, n: int, spread: float, seed: int, show_progress: bool = True,
                    workers: int | None = None, progress: Callable[[int], None] | None = None,
                    cancel: threading.Event | None = None) -> tuple[dict[str, Any], dict[str, np.ndarray], np.ndarray]:
    """Returns (summary, RMS e1 [rad] per plant per controller, the drawn factors).

    ``summary["controllers"][name]`` holds ``fraction_stable`` (neither diverged nor unstable,
    :mod:`flexrt.sim.instability`), the counts ``diverged`` and ``unstable`` (bounded but not settling; the
    diverged not counted again) and ``rms_e1`` percentiles p5 / p50 / p95 and max [rad] over the stable plants.
    The same n, spread and seed draw the same plants.
    ``workers``: the threads the plants are spread over (default: one per CPU); every controller's plants are
    in one queue, so the threads stay busy to the end. ``progress(plant_runs)`` is called as plants finish (from
    the calling thread; n per controller in all); ``show_progress`` draws a bar instead when it is not given.
    ``cancel`` set: no further slice of plants starts (an interrupted caller; the result is then incomplete).
    """
    factors = draw_factors(n, spread, seed)
    names = list(cfg.controllers)
    steps = int(round(cfg.duration * cfg.rate_hz))
    params = batch_params(cfg, factors)
    bar = None
    if progress is None:
        bar = _progress_bar(len(names) * n, f"monte carlo {n} plants x {len(names)} controllers", show_progress)
        progress = bar.update
    results: dict[str, BatchResult] = {}
    batches: dict[str, Batch] = {}

    def prepared() -> Iterator[Batch]:  # each controller's plants start running while the next is prepared
        for name in names:
            try:
                batches[name] = prepare(cfg, name, params, steps)
            except TraceTooLong:  # too long to compile: the numpy loop (simulate_batch's fallback)
                results[name] = simulate_batch(cfg, name, factors, progress=lambda _: progress(n))
                continue
            yield batches[name]

    run_batches(prepared(), workers, progress, cancel)
    if bar is not None:
        bar.close()
    for name, b in batches.items():
        results[name] = batch_result(cfg, name, b.e1, b.uu, b.div_k)
    results = {name: results[name] for name in names}
    t = np.arange(steps) / cfg.rate_hz
    summary: dict[str, Any] = {"n": n, "spread": spread, "seed": seed, "duration": cfg.duration, "controllers": {}}
    rms: dict[str, np.ndarray] = {}
    clamp = drive_clamp(cfg)
    for name, res in results.items():
        r = batch_rms_e1(res.e1, t, cfg.metrics.window)
        rms[name] = r
        unstable = judge(res.e1, res.u, t, cfg.metrics.window, clamp, res.diverged).unstable
        ok = r[~unstable]
        pct = np.percentile(ok, [5, 50, 95]) if ok.size else [np.nan] * 3
        summary["controllers"][name] = {
            "kind": cfg.controllers[name].kind,
            "fraction_stable": float(np.mean(~unstable)),
            "diverged": int(res.diverged.sum()),
            "unstable": int((unstable & ~res.diverged).sum()),
            "rms_e1": {"p5": _f(pct[0]), "p50": _f(pct[1]), "p95": _f(pct[2]),
                       "max": _f(np.max(ok)) if ok.size else None},
        }
    return summary, rms, factors


def _f(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress_bar(total: int, desc: str, show: bool) -> Any:
    if not show:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="step", unit_scale=True, leave=False)
