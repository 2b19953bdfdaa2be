"""The batch closed loop, compiled: :func:`flexrt.sim.closed_loop.batch_period` traced once, then run by numba.

The period of the batch simulation (sensing, the :class:`~flexrt.control.runtime.ControlStep`, the divergence
check, the :class:`~flexrt.model.plant.Plant`'s RK4) is run on symbols with :data:`flexrt.sim.trace_ops.TRACE`; the
straight-line source it records is compiled with numba and looped over the samples of each plant, the plants in
parallel threads (the compiled loop releases the GIL). No law, observer or plant is written again: what runs is
their trace, operation for operation, so plant i's columns are :func:`flexrt.sim.closed_loop.simulate`'s on
that plant to the bit (tests/sim).

Sample 0 is run by the scalar code itself (the laws' first call initialises their command filters: a branch the
later samples do not take); from sample 1 on, a branch of the control step on the sample index alone (the enable
ramp) is decided per sample by the trace's guards: each distinct case is one traced function, and a per-sample
index picks it. Gains and model values are constants passed at run time (not written into the source), so another
controller of the same structure reuses the compiled code: in this process (a dict) and across processes (the
generated module is written under the user's cache directory, ``~/.cache/flexrt/kernels``, where numba caches its
machine code; ``FLEXRT_KERNEL_CACHE`` overrides the place). A new structure costs numba about 6 s of CPU to
compile (a ~1700-line straight-line function); a cached one loads in well under a second.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexrt.config import RunConfig
from flexrt.model.build import encoder_noise, make_plant
from flexrt.model.plant import Plant
from flexrt.ops import SCALAR
from flexrt.sim.closed_loop import batch_period, history_length, initial_control_step, reset_batch_step
from flexrt.sim.kernels import runner
from flexrt.sim.trace_ops import TRACE
from flexrt.sim.tracing import Program, Trace, TraceTooLong

N_OUT = 3  # e1, u, diverged (1.0 / 0.0)
MAX_LINES = 2600  # numba's compile time grows faster than linearly: ~6 s CPU at 1700 lines (RK4 x 10), far more
# at 3000 (x 20); past this the caller runs the numpy loop instead
MAX_VARIANTS = 4  # each is compiled on its own (the enable ramp makes 2)

_TABLE_CACHE: dict[Any, np.ndarray] = {}  # time tables (reference, disturbance) by function, times and length


@dataclass
class Kernel:
    """The traced variants of one controller on the configured sensing, ready to run."""

    program: Program
    traces: list[Trace]
    vidx: np.ndarray  # (n,) variant per sample (sample 0 is run by the scalar code)
    n_state: int  # the state vector: plant x (4, more with modes), past commands, then ControlStep.state_vector()
    source: str


def _plant(cfg: RunConfig, ops: Any, params: tuple[Any, ...], disturbance: Any) -> Plant:
    plant = make_plant(cfg, ops=ops, I=params[0], J=params[1], K=params[2], mgl=params[3])
    plant.disturbance = disturbance
    return plant


def _layout(cfg: RunConfig) -> tuple[int, int]:
    """(plant states, past commands) at the head of the state vector; the control step's state follows."""
    return make_plant(cfg).n_states, history_length(cfg)


def _trace(program: Program, cfg: RunConfig, name: str, n_state: int, k: int) -> Trace:
    """Trace one period at sample k >= 1 (the laws past their first call) on a symbolic state ``z``."""
    tr = Trace(program, k)
    tr.max_lines = MAX_LINES
    step = initial_control_step(cfg, name, TRACE)
    step.reference = program.time_function(step.reference, 5)
    params = tuple(tr.load(f"P[{j}]") for j in range(4))
    plant = _plant(cfg, TRACE, params, program.time_function(make_plant(cfg).disturbance, 1))
    noise = encoder_noise(cfg)
    nx, nh = _layout(cfg)
    z = [tr.load(f"z[{j}]") for j in range(n_state)]
    step.load_state_vector(z[nx + nh:])
    x_next, history, u, e1, bad = batch_period(step, plant, cfg, tr.index(), tuple(z[:nx]), z[nx:nx + nh], TRACE,
                                               None if noise is None else program.time_function(noise, 2))
    zn = [*x_next, *history, *step.state_vector()]
    if len(zn) != n_state:
        raise AssertionError("the control step's state vector changed size")
    for j, v in enumerate(zn):
        tr.lines.append(f"zn[{j}] = {tr.operand(v)}")
    tr.lines.append(f"o[0] = {tr.operand(e1)}")
    tr.lines.append(f"o[1] = {tr.operand(u)}")
    tr.lines.append(f"o[2] = 1.0 if {tr.operand(bad)} else 0.0")
    return tr


def first_period(cfg: RunConfig, name: str, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample 0 of each plant, run by the scalar code itself (the laws' first call initialises their filters,
    a branch the steady trace does not take): (N, state) states at sample 1 and (N, 3) outputs."""
    rows, outs = [], []
    disturbance = make_plant(cfg).disturbance
    step = initial_control_step(cfg, name)
    noise = encoder_noise(cfg)
    for p in params:
        reset_batch_step(step, cfg)
        plant = _plant(cfg, SCALAR, tuple(float(v) for v in p), disturbance)
        x0 = plant.initial(cfg.plant.initial_state)
        x_next, history, u, e1, bad = batch_period(step, plant, cfg, 0, x0, [0.0] * history_length(cfg), SCALAR,
                                                   noise)
        rows.append([*x_next, *history, *step.state_vector()])
        outs.append([e1, u, 1.0 if bad else 0.0])
    return np.array(rows, dtype=float).reshape(len(params), -1), np.array(outs, dtype=float).reshape(-1, N_OUT)


def build(cfg: RunConfig, name: str, n: int, n_state: int | None = None) -> Kernel:
    """Trace the variants samples 1 .. n-1 need (one, unless a branch on k splits them), generate the runner.
    ``n_state``: the state vector's length, when the caller knows it (else a control step is built for it)."""
    program = Program()
    traces: list[Trace] = []
    vidx = np.zeros(n, dtype=np.int64)
    if n_state is None:
        n_state = sum(_layout(cfg)) + len(initial_control_step(cfg, name).state_vector())
    checks: list[list[tuple[Any, bool]]] = []
    for k in range(1, n):
        for j, guards in enumerate(checks):
            if all(bool(g(k)) == want for g, want in guards):
                vidx[k] = j
                break
        else:
            tr = _trace(program, cfg, name, n_state, k)
            traces.append(tr)
            checks.append([(eval(f"lambda k: {g}", {"math": math, "np": np}), want)  # noqa: S307 - from the trace
                           for g, want in tr.guards])
            vidx[k] = len(traces) - 1
    if len(traces) > MAX_VARIANTS:
        raise TraceTooLong(f"{len(traces)} variants")
    return Kernel(program, traces, vidx, n_state, _source(traces))


def _source(traces: list[Trace]) -> str:
    """The generated module: one function per variant, and ``run``, the loop over plants lo..hi-1 and samples (it
releases the GIL: threads run slices of the plants in parallel)."""
    head = ["import math", "import numpy as np", "from numba import njit", ""]
    body: list[str] = []
    for i, tr in enumerate(traces):
        body.append('@njit(cache=True, error_model="numpy", nogil=True)')
        body.append(f"def _v{i}(k, z, P, tab, c, zn, o):")
        body.extend("    " + line for line in tr.lines)
        body.append("")
    calls = []
    for i in range(len(traces)):
        kw = "if" if i == 0 else "elif"
        calls.append(f"            {kw} v == {i}:\n                _v{i}(k, z, Pp, tab, c, zn, o)")
    body += [
        '@njit(cache=True, error_model="numpy", nogil=True)',
        "def run(P, z1, vidx, tab, c, e1, uu, div_k, lo, hi):",
        "    n = vidx.shape[0]",
        "    for p in range(lo, hi):",
        "        if div_k[p] >= 0:",
        "            continue",
        "        z = z1[p].copy()",
        "        zn = np.empty_like(z)",
        f"        o = np.empty({N_OUT})",
        "        Pp = P[p]",
        "        for k in range(1, n):",
        "            v = vidx[k]",
        *calls,
        "            e1[k, p] = o[0]",
        "            uu[k, p] = o[1]",
        "            if o[2] != 0.0:",
        "                div_k[p] = k",
        "                break",
        "            z, zn = zn, z",
        "",
    ]
    return "\n".join(head + body)


def map_source(tr: Trace) -> str:
    """A generated module whose ``run(P, Z, c, out)`` evaluates a traced map ``z -> zn`` (its lines write ``zn``)
    at each row of Z with the parameters of the same row of P, into that row of ``out``."""
    return "\n".join([
        "import math", "import numpy as np", "from numba import njit", "",
        '@njit(cache=True, error_model="numpy", nogil=True)',
        "def _f(k, z, P, tab, c, zn, o):",
        *("    " + line for line in tr.lines),
        "",
        '@njit(cache=True, error_model="numpy", nogil=True)',
        "def run(P, Z, c, out):",
        "    tab = np.zeros((1, 1))",
        "    o = np.empty(1)",
        "    for m in range(Z.shape[0]):",
        "        _f(0, Z[m], P[m], tab, c, out[m], o)",
        "",
    ])


def default_threads() -> int:
    """The CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class Batch:
    """One controller's plants, prepared to run: sample 0 done, the compiled loop loaded, the output arrays.

    ``run_slice(lo, hi)`` runs plants lo..hi-1 from sample 1 on (it releases the GIL, so slices of one batch, or
    of several, run in parallel threads); each plant's columns depend on that plant alone, so any split over
    slices gives the same bits."""

    e1: np.ndarray  # (n, N) [rad]
    uu: np.ndarray  # (n, N) [N m]
    div_k: np.ndarray  # (N,) the sample each plant diverged at, -1: stable
    fn: Any = None  # the compiled ``run`` (None: nothing left to run)
    args: tuple[Any, ...] = ()

    @property
    def plants(self) -> int:
        return int(self.div_k.shape[0])

    def run_slice(self, lo: int, hi: int) -> None:
        if self.fn is not None and hi > lo:
            self.fn(*self.args, lo, hi)


def prepare(cfg: RunConfig, name: str, params: np.ndarray, n: int) -> Batch:
    """Plants ``params`` (N, 4: I, J, K, MgL) for n samples, ready to run: sample 0 run by the scalar code, the
    kernel traced and loaded (compiled once per structure). Raises :class:`TraceTooLong` for a trace too long
    to compile."""
    params = np.ascontiguousarray(params, dtype=float).reshape(-1, 4)
    N = params.shape[0]
    e1 = np.full((n, N), np.nan)
    uu = np.full((n, N), np.nan)
    div_k = np.full(N, -1, dtype=np.int64)
    if n == 0 or N == 0:
        return Batch(e1, uu, div_k)
    z1, o0 = first_period(cfg, name, params)
    e1[0], uu[0] = o0[:, 0], o0[:, 1]
    div_k[o0[:, 2] != 0.0] = 0
    if n == 1:
        return Batch(e1, uu, div_k)
    kernel = build(cfg, name, n, z1.shape[1])
    tab = kernel.program.table_values(n, _TABLE_CACHE)
    c = np.array(kernel.program.consts or [0.0], dtype=float)
    fn = runner(kernel.source)
    return Batch(e1, uu, div_k, fn, (params, np.ascontiguousarray(z1), kernel.vidx, tab, c, e1, uu, div_k))


def run_batches(batches: Iterable[Batch], threads: int | None = None,
                progress: Callable[[int], None] | None = None, cancel: threading.Event | None = None) -> None:
    """Run prepared batches to their end, their plants in slices over ``threads`` threads (default: one per CPU
    this process may use) from one shared queue, so that no thread idles while another still has plants, of
    this batch or the next. ``batches`` is consumed lazily: a batch's slices start while the next is still
    being prepared (traced, tabulated, loaded) in this thread. ``progress(plants)`` is called as slices finish
    (from the calling thread). Once ``cancel`` is set, no further slice starts (their plants' rows stay NaN), so an
    interrupted caller is not kept waiting for the whole batch."""
    nthreads = threads or default_threads()
    cancel = cancel or threading.Event()

    def run_slice(b: Batch, lo: int, hi: int) -> None:
        if not cancel.is_set():
            b.run_slice(lo, hi)

    if nthreads == 1:
        for b in batches:
            run_slice(b, 0, b.plants)
            if progress is not None and b.fn is not None:
                progress(b.plants)
        return
    with ThreadPoolExecutor(nthreads) as pool:
        futures: dict[Any, int] = {}
        for b in batches:
            if b.fn is None:
                continue
            # slices small enough to balance the threads' ends (plants differ little in cost; a shared host's
            # load does)
            size = max(1, -(-b.plants // (4 * nthreads)))
            for lo in range(0, b.plants, size):
                hi = min(lo + size, b.plants)
                futures[pool.submit(run_slice, b, lo, hi)] = hi - lo
        for f in as_completed(futures):
            f.result()
            if progress is not None:
                progress(futures[f])


def run(cfg: RunConfig, name: str, params: np.ndarray, n: int,
        threads: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plants ``params`` (N, 4: I, J, K, MgL) for n samples -> e1 (n, N) [rad], u (n, N) [N m] and the sample
    each plant diverged at (-1: stable). A diverged plant's rows after that sample are NaN. The plants are split
    over ``threads`` threads (default: one per CPU this process may use)."""
    b = prepare(cfg, name, params, n)
    run_batches([b], threads)
    return b.e1, b.uu, b.div_k
