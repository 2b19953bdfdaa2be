"""``flexrt run``: bring the drive up, run the control cycle on the CAN bus, stop safely, write the records.

:func:`execute` writes ``records.npz`` (per-cycle records, see :mod:`flexrt.master.records`) and ``timing.json`` into
the output folder whatever happens, and returns the error (if any) for the caller to report. Two exceptions: a bus
another master holds (:class:`~flexrt.app.supervision.claims.BenchBusy`, exit 2) writes nothing; an interruption is
re-raised after the files are written.

Errors are named by their cause: a bus that fails under the loop (the hub gone, the interface down) is a
:class:`~flexrt.errors.BusError` (exit 5) even where a watchdog saw it first; a watchdog stop right after a host stall
names the stall (:mod:`flexrt.app.supervision.stalls`). A clean-up that fails (a dead bus's shutdown) is a note and
never hides the run's own outcome or its files.
"""

from __future__ import annotations

import contextlib
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from flexrt.app.bench.recording import start_recorder, stop_recorder
from flexrt.app.supervision.causes import bus_gone, close_bus, collect_failures, name_the_cause
from flexrt.app.supervision.causes import one_line as _one_line
from flexrt.app.supervision.claims import BenchBusy, bus_claim
from flexrt.app.supervision.interrupts import terminate_interrupts
from flexrt.app.supervision.processes import Child, child_env
from flexrt.bus.resolve import ResolvedBus, open_bus, resolve_bus
from flexrt.config import RunConfig, to_mapping
from flexrt.master.bringup.dryrun import DryRunReport, rehearse
from flexrt.master.bringup.release import release_drive
from flexrt.master.bringup.session import DriveSession, bringup_filters
from flexrt.master.cycle.loop import ControlLaw, ControlLoop, LoopResult, StepFactory, loop_filters, stop_on_signals
from flexrt.master.records import timing_summary
from flexrt.model.build import drive_scaling
from flexrt.rt.process import RealtimeReport, cpu_latency, enter_realtime, frozen_gc, leave_realtime
from flexrt.rt.timer import make_timer

SPIN = 150e-6  # [s] busy wait before each deadline (absorbs the VM's ~50 us timer wake-up latency)
SPIN_MAX_FRACTION = 0.2  # of the period
RECORDS_FILE = "records.npz"
RECORDS_STREAM = "records.stream"  # the same rows, streamed as the run goes (flexrt.master.records)
TIMING_FILE = "timing.json"
RELEASE_SDO_TIMEOUTS = 4  # the exit path's disarm gives up after this many SDO timeouts (plus a second)


@dataclass
class RunOutcome:
    """What a run did; ``timing`` is what went into timing.json."""

    result: LoopResult | None
    timing: dict[str, Any]
    out_dir: Path
    error: BaseException | None = None
    notes: list[str] = field(default_factory=list)


def default_step_factory(cfg: RunConfig, name: str) -> ControlLaw:
    from flexrt.control.runtime import build_control_step  # the lead's control law

    return build_control_step(cfg, name)


def dry_run(cfg: RunConfig, bus_cfg: Any = None) -> DryRunReport:
    """``flexrt run --dry-run``: bring-up to NMT start, then the drive left as found
    (:mod:`flexrt.master.bringup.dryrun`)."""
    with terminate_interrupts(), resolve_bus(bus_cfg or cfg.bus) as resolved, \
            DriveSession(cfg, open_bus(resolved.config, bringup_filters(cfg.drive.node_id))) as session:
        return rehearse(session)


def execute(cfg: RunConfig, out_dir: Path, *, duration: float | None = None, bus_cfg: Any = None,
            step_factory: StepFactory | None = None, log: Any = None, mcap: bool = False,
            live: int | None = None) -> RunOutcome:
    """Resolve the bus, bring up, cycle for ``duration`` [s], stop; records and timing.json always written.

    ``mcap``: a recorder process beside the loop writes ``run.mcap`` from the records' stream
    (:mod:`flexrt.app.bench.recording`; ``flexrt hil`` runs its own for the whole bench); ``live``: it serves the
    live view on that port too.

    Errors (BringUpError, SafetyStop, BusError, ...) are returned in ``RunOutcome.error`` after the files are
    written; the caller decides how to report them.
    """
    say = log or (lambda *a, **k: None)
    out_dir = Path(out_dir)
    duration = cfg.hil.duration if duration is None else duration
    loop: ControlLoop | None = None
    result: LoopResult | None = None
    error: BaseException | None = None
    rt = RealtimeReport()
    resolved: ResolvedBus | None = None
    timer_kind = ""
    info: Any = None
    session: DriveSession | None = None
    notes: list[str] = []
    first_deadline: float | None = None
    gone: str | None = None  # why the bus cannot be opened after an error (causes.bus_gone)
    stopped_at: float | None = None  # CLOCK_MONOTONIC when the loop's error reached us
    failed: list[BaseException] = []  # what the clean-up raised (a dead bus's shutdown, ...)
    recorder: Child | None = None
    with contextlib.ExitStack() as stack:
        stack.push(collect_failures(failed))  # the last to run: no clean-up error escapes before the files are written
        try:
            stack.enter_context(terminate_interrupts())
            resolved = stack.enter_context(resolve_bus(bus_cfg or cfg.bus))
            stack.enter_context(bus_claim(resolved.config))  # BenchBusy: another master has this bus
            out_dir.mkdir(parents=True, exist_ok=True)
            say(f"flexrt run: bus {resolved.description}")
            if mcap:  # before the loop's process goes real-time: the recorder runs at normal priority
                recorder = _start_recorder(cfg, out_dir, live, say)
            name = cfg.hil_controller()
            step = (step_factory or default_step_factory)(cfg, name)
            step(0, 0.0)  # warm-up (first-call costs), then back to the initial state
            step.reset()
            node = cfg.drive.node_id
            loop_bus = open_bus(resolved.config, loop_filters(node, cfg.drive.pdo_layout), receive_own_messages=True)
            stack.callback(close_bus, loop_bus)
            session = DriveSession(cfg, open_bus(resolved.config, bringup_filters(node)))
            stack.callback(_quiet, session.close)
            info = session.bring_up()
            notes += [f"drive: {n}" for n in info.notes]
            say(f"flexrt run: drive node {node} up (vendor 0x{info.vendor_id:08X}, product 0x{info.product_code:08X},"
                f" CST), controller {name!r}, {cfg.rate_hz:g} Hz for {duration:g} s")
            loop = ControlLoop(cfg, loop_bus, step, drive_scaling(cfg), duration=duration,
                               master_heartbeat=(session.master_id, cfg.wall_ms(cfg.drive.heartbeat_ms) / 1000.0),
                               status=None if log is None else lambda s: say(f"flexrt run: {s}"))
            try:  # the flight recorder: the records on disk as the run goes (records.stream), readable after SIGKILL
                loop.records.stream_to(out_dir / RECORDS_STREAM, {"rate_hz": cfg.rate_hz, "node_id": node})
            except OSError as e:
                notes.append(f"records not streamed to {RECORDS_STREAM}: {e.strerror or e}")
            wall = cfg.period * cfg.hil.time_scale
            timer = make_timer(wall, min(SPIN, SPIN_MAX_FRACTION * wall) if cfg.realtime.enabled else 0.0)
            stack.callback(timer.close)
            timer_kind = timer.kind
            rt = enter_realtime(cfg.realtime.enabled, cfg.realtime.cpu)
            stack.callback(leave_realtime)
            if cfg.realtime.enabled:
                stack.enter_context(cpu_latency(cfg.realtime.cpu_latency_us, rt))
            with stop_on_signals(loop), frozen_gc():
                # the loop's bus alone from here: heartbeat and the stop's NMT are the loop's raw frames. Handed
                # over only now, so that the bring-up's heartbeat thread covers the set-up above (a collection of
                # the whole heap among it), and the loop sends its first heartbeat at once
                session.hand_over()
                stack.callback(_release, cfg, resolved, session, notes, say)
                first_deadline = time.monotonic() + 0.05
                result = loop.run(timer, first_deadline)
        except BaseException as e:  # noqa: BLE001 - reported after the records are written
            error = e
            stopped_at = time.monotonic()  # the loop's stop sequence is done (host stalls: app/supervision/stalls.py)
            gone = bus_gone(resolved, e)  # now, while the bus (and a hub we started) still stands
        finally:
            leave_realtime()
    for e in failed:  # a clean-up that failed: the run's own outcome stays
        if error is None and isinstance(e, KeyboardInterrupt):
            error = e
        else:
            notes.append(f"clean-up: {_one_line(e) or type(e).__name__}")
    if isinstance(error, BenchBusy):
        raise error
    hub = resolved is not None and resolved.config.interface == "remote"
    error, stops = name_the_cause(cfg, loop, error, first_deadline, gone, stopped_at, hub)
    if loop is not None and loop.records.stream_error:
        notes.append(f"flight recorder stopped: {loop.records.stream_error}")
    if info is None and session is not None:  # bring-up failed: what it had skipped so far
        notes += [f"drive: {n}" for n in session.sdo.notes]
    rt.notes[:0] = notes
    try:
        timing = write_outputs(cfg, out_dir, loop, result, error, rt, resolved, timer_kind, info, stops)
    finally:
        if recorder is not None:  # after the stream's last flush (in write_outputs): run.mcap finished
            stop_recorder(recorder, lambda s: say(f"flexrt run: {s}"))
    if isinstance(error, KeyboardInterrupt):
        raise error
    return RunOutcome(result, timing, out_dir, error, rt.notes)


def _start_recorder(cfg: RunConfig, out_dir: Path, live: int | None, say: Any) -> Child:
    config = out_dir / "config.yaml"
    if not config.exists():  # the resolved config, into the recording
        config.write_text(yaml.safe_dump(to_mapping(cfg), sort_keys=False))
    recorder = start_recorder(out_dir, live, child_env())
    say(f"flexrt run: recording {out_dir / 'run.mcap'}"
        + (f", live view on ws://127.0.0.1:{live}" if live is not None else ""))
    return recorder


def _release(cfg: RunConfig, resolved: ResolvedBus, session: DriveSession, notes: list[str], say: Any) -> None:
    """Exit path after the hand-over: the drive's heartbeat consumer disarmed, NMT pre-operational (a note if not)."""
    node = cfg.drive.node_id
    try:
        problem = release_drive(lambda: open_bus(resolved.config, bringup_filters(node)), node, session.master_id,
                                session.consumer_sub, cfg.supervision.sdo_timeout,
                                RELEASE_SDO_TIMEOUTS * cfg.supervision.sdo_timeout + 1.0)
    except BaseException as e:  # noqa: BLE001 - a second Ctrl-C, ...: the run's own outcome stays
        problem = type(e).__name__
    if problem is not None:
        sub = session.consumer_sub
        what = f"0x1016:{sub} (heartbeat consumer) not disarmed" if sub is not None else "NMT pre-operational not sent"
        notes.append(f"drive: {what} at exit ({problem}): the drive may fault on heartbeat loss")
        say(f"flexrt run: {notes[-1]}")


def _quiet(fn: Any) -> None:
    with contextlib.suppress(Exception):
        fn()


def write_outputs(cfg: RunConfig, out_dir: Path, loop: ControlLoop | None, result: LoopResult | None,
                  error: BaseException | None, rt: RealtimeReport, resolved: ResolvedBus | None, timer_kind: str,
                  info: Any, stops: dict[str, Any] | None = None) -> dict[str, Any]:
    """records.npz (if the loop ran) and timing.json (always); ``stops``: :func:`name_the_cause`'s times."""
    out_dir.mkdir(parents=True, exist_ok=True)
    timing: dict[str, Any] = {"rate_hz": cfg.rate_hz, "period_s": cfg.period, "node_id": cfg.drive.node_id,
                              "controller": _safe(cfg.hil_controller)}
    if loop is not None:
        summary = timing_summary(loop.records)
        timing.update(summary)
        timing["bad_frames"] = loop.bad_frames
        timing["late_frames"] = loop.late_frames
        timing["counters"] = loop.counters()
        timing["diverged_at"] = loop.diverged_at
    else:
        timing.update({"cycles": 0, "missed": 0, "overruns": 0, "bad_frames": 0})
    timing.update({
        "completed": bool(result and result.completed),
        "end": (result.reason if result else None) or (_one_line(error) if error else "not started"),
        "error": _one_line(error) if error else None,
        "scheduler": rt.scheduler,
        "priority": rt.priority,
        "cpu": rt.cpu,
        "timer": timer_kind,
        "timer_slack_ns": rt.timer_slack_ns,
        "cpu_latency_us": rt.cpu_latency_us,
        "notes": rt.notes,
        "bus": resolved.description if resolved is not None else None,
        "drive": asdict(info) if info is not None else None,
        **(stops or {}),
    })
    if loop is not None:
        loop.records.save(out_dir / RECORDS_FILE, timing)
    (out_dir / TIMING_FILE).write_text(json.dumps(timing, indent=2) + "\n")
    return timing


def _safe(fn: Any) -> Any:
    try:
        return fn()
    except Exception:  # noqa: BLE001
        return None


def fmt_percentiles(stats: dict[str, Any] | None) -> str:
    if not stats or stats.get("p50") is None:
        return "-"
    return f"p50 {stats['p50']:.0f} / p99 {stats['p99']:.0f} / p99.9 {stats['p999']:.0f} / max {stats['max']:.0f} us"


def print_summary(outcome: RunOutcome) -> None:
    t = outcome.timing
    print(f"flexrt run: {t.get('cycles', 0)} cycles at {t['rate_hz']:g} Hz, missed {t.get('missed', 0)}, "
          f"overruns {t.get('overruns', 0)}, bad frames {t.get('bad_frames', 0)}; {t['scheduler']}, {t['timer']}")
    print(f"  wake lateness      {fmt_percentiles(t.get('wake_lateness_us'))}")
    print(f"  sample-to-command  {fmt_percentiles(t.get('sample_to_command_us'))}")
    print(f"  compute            {fmt_percentiles(t.get('compute_us'))}")
    for note in outcome.notes:
        print(f"  note: {note}")
    print(f"  -> {outcome.out_dir / RECORDS_FILE}, {outcome.out_dir / TIMING_FILE}")

