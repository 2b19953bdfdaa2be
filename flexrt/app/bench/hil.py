"""Hardware-in-the-loop orchestration: bus, emulated drive process, controller process, bus log, clean stop.

Flow of :func:`run_hil`:

1. resolve the bus (``auto``: vcan0 if up, else the embedded loopback hub (python-can-remote protocol) on 127.0.0.1);
2. the bus log ``DIR/bus.log`` (candump -L, every frame, bring-up SDO included): on the embedded loopback server it
   is written inside the server process (:mod:`flexrt.bus.loopback`; no extra websocket client, which would slow
   every frame's fan-out); on socketcan and configured buses by a ``can.Logger`` on a Bus of its own here;
3. start the recorder (``DIR/run.mcap`` from the streams and the bus log as they grow, and with ``--live`` the live
   view: :mod:`flexrt.app.bench.recording`), and the emulator ``python -m emulator CONFIG --interface I --channel C
   --record DIR/plant.npz [--clock M]``, and wait for their ready lines;
4. start the controller ``python -m flexrt run CONFIG --out DIR --interface I --channel C --duration S`` and wait;
5. stop everything (controller, emulator, then the recorder, which finishes run.mcap: SIGINT to the process group,
   then SIGTERM/SIGKILL after timeouts; the logger; the server), on every path including Ctrl-C: no orphan processes;
6. ``timing.png`` from the records, and :func:`finish_run_folder` (the offline simulation beside the bench run).

Every child runs in its own process group (``start_new_session``) with its output in ``DIR/<name>.log``, and dies
with this process (``PR_SET_PDEATHSIG``: :mod:`flexrt.app.supervision.processes`), SIGKILL of ``flexrt hil`` included.

Supervision: SIGINT, SIGTERM and SIGHUP reach the controller at once, from the signal handler, as SIGINT (its stop
sequence puts torque 0 on the bus within a period or two), then everything is stopped as above. A real-time bench
(``realtime.enabled``) holds the machine's bench claim, and every bench its bus's claim
(:mod:`flexrt.app.supervision.claims`): a second one refuses in one line (exit 2) before it writes anything. A stop on
the drive's communication watchdogs right after a host stall is reported as that stall
(:mod:`flexrt.app.supervision.stalls`).

Placement (only with ``realtime.enabled``): the embedded bus server is pinned to ``realtime.bus_cpu`` under SCHED_FIFO
``realtime.bus_priority`` before any client connects (its per-client threads inherit both), the emulator to
``realtime.emulator_cpu`` / ``realtime.emulator_priority`` right after it starts; the controller pins itself to
``realtime.cpu`` at SCHED_FIFO 80. ``null`` CPU: not pinned; priority 0: normal scheduler; a refusal is noted and the
bench goes on.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import yaml

from flexrt.app.bench.recording import READY_TIMEOUT as RECORDER_READY_TIMEOUT
from flexrt.app.bench.recording import check_live_port, start_recorder, stop_recorder
from flexrt.app.bench.recover import recover_run_folder
from flexrt.app.bench.report import plot_timing
from flexrt.app.supervision.claims import bench_claim, bus_claim
from flexrt.app.supervision.drivealone import let_the_drive_react
from flexrt.app.supervision.interrupts import forwarding_interrupts
from flexrt.app.supervision.processes import Child, child_env, place_process
from flexrt.app.supervision.stalls import explain_stop
from flexrt.bus.resolve import open_bus, resolve_bus
from flexrt.config import BusConfig, RunConfig, to_mapping, validate
from flexrt.errors import HilError
from flexrt.rt.process import polling_idle

EMULATOR_READY = "flexrt-emulator: ready"
READY_TIMEOUT = 60.0  # [s] for the emulator to listen (its imports take 15-90 s cold in the TCG micro-VM)
BRINGUP_MARGIN = 60.0  # [s] beyond the wall-clock duration (duration x time_scale) before the controller is stopped


@dataclass
class HilResult:
    bus: str
    exit_codes: dict[str, int | None]
    out_dir: Path
    timing: dict[str, Any] | None
    summary: dict[str, Any] | None
    controller_error: str | None = None
    interrupted: bool = False  # Ctrl-C / SIGINT: everything was stopped, the run folder written anyway


class BenchWatcher(Protocol):
    """What a caller beside the bench (the fault campaign's injector) is told as the bench comes up, as data."""

    def bus_up(self, bus: BusConfig, server_pid: int | None) -> None: ...  # the bus the bench runs on, its server

    def process_up(self, name: str, pid: int) -> None: ...  # "emulator" (listening), then "controller" (started)


class Unwatched:
    """The bench with nobody beside it: told everything, does nothing."""

    def bus_up(self, bus: BusConfig, server_pid: int | None) -> None:
        pass

    def process_up(self, name: str, pid: int) -> None:
        pass


UNWATCHED = Unwatched()


def emulator_command(config: Path, interface: str, channel: str | None, record: Path, clock: str | None) -> list[str]:
    cmd = [sys.executable, "-m", "emulator", str(config), "--interface", interface, "--record", str(record)]
    if channel is not None:
        cmd += ["--channel", channel]
    if clock is not None:
        cmd += ["--clock", clock]
    return cmd


def controller_command(config: Path, out_dir: Path, interface: str, channel: str | None, duration: float,
                       extra: tuple[str, ...] = ()) -> list[str]:
    cmd = [sys.executable, "-m", "flexrt", "run", str(config), "--out", str(out_dir), "--interface", interface,
           "--duration", repr(duration), "--no-mcap", *extra]  # the bench's recorder writes the run's MCAP
    if channel is not None:
        cmd += ["--channel", channel]
    return cmd


def run_hil(cfg: RunConfig, config_path: Path, out_dir: Path, *, duration: float | None = None,
            clock: str | None = None, time_scale: float | None = None, emulator_cmd: list[str] | None = None,
            log: Callable[[str], None] = print, echo_children: bool = True, report: bool = True,
            controller_args: tuple[str, ...] = (), watch: BenchWatcher = UNWATCHED,
            live: int | None = None) -> HilResult:
    """Run emulator + controller on one bus for ``duration`` [s] of control; see the module docstring.

    ``clock`` / ``time_scale`` override ``emulator.clock`` / ``hil.time_scale``; the resolved config is written to
    ``DIR/config.yaml`` and both processes run from it. ``emulator_cmd`` replaces the emulator command (tests);
    interface/channel are appended as ``--interface I --channel C``. ``report``: the sim-style run folder with
    the offline comparison. ``controller_args``: extra arguments of the controller's ``flexrt run`` (``--excite``:
    the identification excitation instead of the controller). ``watch`` is told the bus and the processes as they
    come up. ``live``: serve the live view on that port of 127.0.0.1 (:mod:`flexrt.recording.live`; a taken port is
    refused before anything runs). Returns exit codes and the run's timing; never leaves a child running.
    """
    out_dir = Path(out_dir)
    log = _one_at_a_time(log)  # the children's echo comes from their output threads: whole lines, never mixed
    duration = cfg.hil.duration if duration is None else duration
    cfg = dataclasses.replace(
        cfg, emulator=dataclasses.replace(cfg.emulator, clock=clock or cfg.emulator.clock),
        hil=dataclasses.replace(cfg.hil, duration=duration,
                                time_scale=cfg.hil.time_scale if time_scale is None else time_scale))
    cfg = validate(cfg)
    if live is not None:
        check_live_port(live)
    with bench_claim() if cfg.realtime.enabled else contextlib.nullcontext():  # BenchBusy: nothing written
        return _run_bench(cfg, out_dir, duration, clock, emulator_cmd, log, echo_children, report, controller_args,
                          watch, live)


def _run_bench(cfg: RunConfig, out_dir: Path, duration: float, clock: str | None, emulator_cmd: list[str] | None,
               log: Callable[[str], None], echo_children: bool, report: bool,
               controller_args: tuple[str, ...] = (), watch: BenchWatcher = UNWATCHED,
               live: int | None = None) -> HilResult:
    import can

    out_dir.mkdir(parents=True, exist_ok=True)
    begun = time.time()  # files older than this are an earlier run's
    config_path = out_dir / "config.yaml"
    config_path.write_text(yaml.safe_dump(to_mapping(cfg), sort_keys=False))
    config_path = config_path.resolve()
    env = child_env()
    codes: dict[str, int | None] = {}
    children: list[Child] = []
    recorder: Child | None = None
    echo = (lambda s: log(f"  {s}")) if echo_children else None
    bus_text = ""
    interrupted = False
    with contextlib.ExitStack() as stack:
        resolved = stack.enter_context(resolve_bus(cfg.bus, server_log=out_dir / "bus-server.log",
                                                   bus_log=out_dir / "bus.log"))
        bus_text = resolved.description
        stack.enter_context(bus_claim(resolved.config))  # the controller, our child, runs under it
        log(f"flexrt hil: bus {bus_text}")
        watch.bus_up(resolved.config, resolved.server.pid if resolved.server is not None else None)
        h = cfg.realtime
        if h.enabled and h.poll_cpus and cfg.hil.time_scale == 1.0:  # slow motion has no microseconds to win
            polling = stack.enter_context(polling_idle(h.poll_cpus, lambda s: log(f"flexrt hil: {s}")))
            if polling:
                log(f"flexrt hil: CPU {', '.join(map(str, polling))} idle by polling during the run (PM QoS)")
        if h.enabled and resolved.server is not None and resolved.server.pid is not None:
            # before any client connects: the per-client threads inherit CPU and policy
            place_process(resolved.server.pid, h.bus_cpu, h.bus_priority, "bus server", log)
        bc = resolved.config
        if not resolved.logs_bus:
            # bus log (candump -L) on a Bus of its own
            log_bus = open_bus(bc)
            stack.callback(_quiet(log_bus.shutdown))
            writer = can.Logger(str(out_dir / "bus.log"))
            notifier = can.Notifier(log_bus, [writer], timeout=0.1)
            stack.callback(_quiet(writer.stop))
            stack.callback(_quiet(notifier.stop))
        def forward(signum: int) -> None:  # from the signal handler: the controller stops now, not after us
            for child in children:
                if child.name == "controller":
                    child.send_signal(signal.SIGINT)

        try:
            stack.enter_context(forwarding_interrupts(forward))
            # the run's MCAP (and the live view): follows the streams and bus.log from their first byte; comes up
            # while the emulator does
            recorder = start_recorder(out_dir, live, env, echo, wait=False)
            emu_cmd = (list(emulator_cmd) + ["--interface", bc.interface] + (["--channel", bc.channel]
                                                                              if bc.channel is not None else [])
                       if emulator_cmd is not None else
                       emulator_command(config_path, bc.interface, bc.channel, out_dir / "plant.npz", clock))
            emulator = Child("emulator", emu_cmd, out_dir / "emulator.log", echo)
            emulator.ready_line = EMULATOR_READY
            children.append(emulator)
            emulator.start(env)
            if h.enabled:
                place_process(emulator.proc.pid, h.emulator_cpu, h.emulator_priority, "emulator", log)
            emulator.wait_ready(READY_TIMEOUT)
            log(f"flexrt hil: emulator ready (pid {emulator.proc.pid})")
            recorder.wait_ready(RECORDER_READY_TIMEOUT)
            log(f"flexrt hil: recording {out_dir / 'run.mcap'}"
                + (f", live view on ws://127.0.0.1:{live}" if live is not None else ""))
            watch.process_up("emulator", emulator.proc.pid)
            controller = Child("controller", controller_command(config_path, out_dir, bc.interface, bc.channel,
                                                                duration, controller_args),
                               out_dir / "controller.log", echo)
            children.append(controller)
            controller.start(env)
            log(f"flexrt hil: controller started (pid {controller.proc.pid}), {duration:g} s of control")
            watch.process_up("controller", controller.proc.pid)
            code = controller.wait(duration * cfg.hil.time_scale + BRINGUP_MARGIN)
            if code is None:
                log("flexrt hil: controller did not finish in time; stopping it")
        except KeyboardInterrupt:
            interrupted = True
            log("flexrt hil: interrupted; stopping the controller first (its stop sequence zeroes the torque)")
        finally:
            # controller first (its stop sequence zeroes the torque), then the drive, then logger and server
            let_the_drive_react(next((c for c in children if c.name == "controller"), None), cfg, log,
                                stopped=_written_since(out_dir / "timing.json", begun))
            for child in reversed(children):
                codes[child.name] = child.stop(signal.SIGINT)
            if recorder is not None:  # last: it reads what the others flushed, then finishes run.mcap
                stop_recorder(recorder, lambda s: log(f"flexrt hil: {s}"))
    log("flexrt hil: exit codes " + ", ".join(f"{k} {v}" for k, v in codes.items()))
    for line in recover_run_folder(out_dir):  # a process killed before its .npz: the finished form from its stream
        log(f"flexrt hil: {line}")
    timing_path = out_dir / "timing.json"
    timing = json.loads(timing_path.read_text()) if timing_path.exists() else None
    records, plant = out_dir / "records.npz", out_dir / "plant.npz"
    if records.exists():
        with contextlib.suppress(Exception):
            plot_timing(records, out_dir / "timing.png")
    summary = (finish_run_folder(cfg, out_dir, records, plant) if report and records.exists() and plant.exists()
               else None)
    ctrl_error = timing.get("error") if timing else None
    if timing is not None and ctrl_error is not None:
        ctrl_error = explain_stop(timing, children[0].lines if children else [], ctrl_error)
    return HilResult(bus_text, codes, out_dir, timing, summary, ctrl_error, interrupted)


def _written_since(path: Path, t: float) -> bool:
    """``path`` exists and was written at or after ``t`` [s, time.time()]."""
    try:
        return path.stat().st_mtime >= t
    except OSError:
        return False


def _one_at_a_time(log: Callable[[str], None]) -> Callable[[str], None]:
    lock = threading.Lock()

    def say(text: str) -> None:
        with lock:
            log(text)
    return say


def _quiet(fn: Callable[[], Any]) -> Callable[[], None]:
    def call() -> None:
        with contextlib.suppress(Exception):
            fn()
    return call


def finish_run_folder(cfg: RunConfig, out_dir: Path, records_path: Path, plant_path: Path) -> dict:
    """The sim-style run folder of the bench (trace, metrics.json with the offline simulation, plots)."""
    from flexrt.app.bench.report import finish_bench_folder

    return finish_bench_folder(cfg, out_dir, records_path, plant_path, cfg.hil.duration)


__all__ = ["Child", "HilError", "HilResult", "place_process", "run_hil", "finish_run_folder"]
