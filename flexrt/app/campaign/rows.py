"""The standard fault campaign's rows, what each must show, and the verdict against it.

Each row is one short bench with one fault at control time 1 s (:data:`AT`). What a row must show
(:func:`expectation`) follows from the fault and the configuration's own limits:

================== =========== =========================================== ==========================================
fault              detected by detected within [cycles]                    then
================== =========== =========================================== ==========================================
foreign frames     controller  3 (its stop)                                stop: quick stop then NMT, one line
torque mismatch    controller  supervision.torque_actual_cycles (its stop) stop, one line
drive fault (EMCY) controller  3 (its stop)                                stop, one line
stall, drop, delay controller  2 (a missed or late sample counted)         ride through below supervision.max_missed
                                                                           and the drive's watchdog, else stop within
                                                                           supervision.max_missed + 2
silence            controller  as stall                                    as stall
duplicate, encoder -           (the controller cannot tell)                no cycle at rated torque, zero torque at
                                                                           any stop
controller signal  the drive   emulator.sync_timeout_periods + 2           the drive's own watchdog ramp to 0
emulator signal    controller  supervision.max_missed + 2 (its stop)       stop; a drive that runs again ends at 0
bus server signal  controller  supervision.max_missed + 2 (its stop)       stop, its line naming the frozen bus server
================== =========== =========================================== ==========================================

Every row also needs: records readable to within 100 ms of the fault, no process of the bench left, no cycle at
rated torque, zero torque after any reaction (the drive's rows), and no stale sample used within 50 cycles of the
fault (by encoder count against the drive's rows, :func:`flexrt.app.campaign.check.stale_used`; not for the rows
whose counts are wrong by design, the encoder faults, nor with a second SYNC producer).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from flexrt.app.supervision.stalls import BUS_FROZEN
from flexrt.config import RunConfig
from flexrt.config import faults as fk
from flexrt.config.faults import CampaignRow, Fault

AT = 1.0  # [s] control time of each standard row's fault
DURATION = 2.5  # [s] of control per standard row
FOREIGN_BOUND = 3  # [cycles] foreign frames and drive faults: the controller's stop within this many cycles
FLAG_BOUND = 2  # [cycles] a missed or late sample counted within this many cycles of the fault


def _row(name: str, **kind: Any) -> CampaignRow:
    return CampaignRow(name=name, duration=DURATION, faults=(Fault(at=AT, **kind),))


def standard_rows() -> tuple[CampaignRow, ...]:
    """The campaign ``flexrt faults`` runs when the config has no ``faults.campaign``."""
    return (
        _row("stall_12ms", stall=fk.Stall(0.012)),
        _row("drop_tpdo_5ms", drop_tpdo=fk.DropTpdo(1.0, 0.005)),
        _row("delay_tpdo_2ms", delay_tpdo=fk.DelayTpdo(0.002, 1.0, 0.010)),
        _row("duplicate_tpdo", duplicate_tpdo=fk.DuplicateTpdo(1.0, 0.1)),
        _row("encoder_glitch", encoder_glitch=fk.EncoderGlitch(2000)),
        _row("encoder_stuck_100ms", encoder_stuck=fk.EncoderStuck(0.1)),
        _row("drive_fault_overcurrent", drive_fault=fk.DriveFault("over_current")),
        _row("drive_fault_encoder", drive_fault=fk.DriveFault("encoder")),
        _row("torque_mismatch", torque_mismatch=fk.TorqueMismatch(0.3, 0.1)),
        _row("silence_50ms", silence=fk.Silence(0.05)),
        _row("rogue_rpdo1", foreign_node=fk.ForeignNode("rpdo1", 0x0F, 1.0, 1000.0, 0.2)),
        _row("second_sync", foreign_node=fk.ForeignNode("sync", rate_hz=1000.0, duration=0.2)),
        _row("foreign_nmt", foreign_node=fk.ForeignNode("nmt", nmt_command=0x80)),
        _row("foreign_sdo", foreign_node=fk.ForeignNode("sdo")),
        _row("sigkill_controller", signal=fk.SignalFault("controller", "SIGKILL", None)),
        _row("sigstop_controller_200ms", signal=fk.SignalFault("controller", "SIGSTOP", 0.2)),
        _row("sigstop_controller", signal=fk.SignalFault("controller", "SIGSTOP", None)),
        _row("sigkill_emulator", signal=fk.SignalFault("emulator", "SIGKILL", None)),
        _row("sigstop_emulator_200ms", signal=fk.SignalFault("emulator", "SIGSTOP", 0.2)),
        _row("sigstop_emulator", signal=fk.SignalFault("emulator", "SIGSTOP", None)),
        _row("sigstop_bus_50ms", signal=fk.SignalFault("bus", "SIGSTOP", 0.05)),
    )


@dataclass(frozen=True)
class Expect:
    """What a row must show: who detects, within how many cycles (None: no bound), and whether the run must stop
    (True), ride through (False) or may do either (None); ``drive_alive``: the drive can act after the fault;
    ``per_sample``: the bound counts the samples that arrived, not cycles (a check on each sample's content cannot
    count a cycle whose sample was missed, which a busy host makes now and then)."""

    detector: Literal["controller", "drive", "none"]
    bound: int | None
    stop: bool | None
    drive_alive: bool = True
    per_sample: bool = False
    names: str | None = None  # the stop's one line must say this (the cause it can prove)

    def text(self) -> str:
        then = {True: "stops", False: "rides through", None: "either"}[self.stop]
        unit = " samples" if self.per_sample else ""
        by = f"{self.detector} <= {self.bound}{unit}" if self.bound is not None else "no detection needed"
        return f"{by}, {then}"


def expectation(fault: Fault, cfg: RunConfig) -> Expect:
    """The expectation for ``fault`` under ``cfg``'s limits (module table)."""
    p: Any = fault.params
    kind, period, h = fault.kind, cfg.period, cfg.supervision
    miss_limit = min(h.max_missed, cfg.emulator.sync_timeout_periods)
    if kind in ("foreign_node", "drive_fault"):
        return Expect("controller", FOREIGN_BOUND, True)
    if kind == "torque_mismatch":
        return Expect("controller", h.torque_actual_cycles, True, per_sample=True)
    if kind in ("stall", "drop_tpdo", "delay_tpdo", "silence"):
        gone = math.ceil(p.duration / period - 1e-9) + (math.ceil(p.delay / period) if kind == "delay_tpdo" else 0)
        return Expect("controller", FLAG_BOUND if gone < miss_limit else h.max_missed + 2, gone >= miss_limit)
    if kind == "signal":
        if p.process == "controller":
            return Expect("drive", cfg.emulator.sync_timeout_periods + 2, True)
        if p.process == "bus":
            return Expect("controller", h.max_missed + 2, True, names=BUS_FROZEN)
        return Expect("controller", h.max_missed + 2, True, drive_alive=p.signal == "SIGSTOP" and
                      p.resume_after is not None)
    return Expect("none", None, None)  # duplicate_tpdo, encoder_glitch, encoder_stuck


def detected(m: dict[str, Any], e: Expect) -> int | None:
    """The detection the expectation is about, in cycles after the fault's cycle (None: none)."""
    if e.detector == "drive":
        return m.get("drive_reaction_after")
    if e.detector == "controller" and e.stop:
        return m.get("controller_stop_after_samples" if e.per_sample else "controller_stop_after")
    return m.get("flagged_after")


def judge(m: dict[str, Any], e: Expect, stopped: bool, message: str | None) -> list[str]:
    """The reasons a row fails (empty: it passes). ``m``: :func:`flexrt.app.campaign.check.measure` plus
    ``records_ok``, ``survivors``; ``stopped``: the run ended early; ``message``: its one line."""
    why: list[str] = []
    if not m.get("injected"):
        return ["the fault never took effect"]
    n = detected(m, e)
    if e.bound is not None and (n is None or n > e.bound):
        at = f"after {n} samples" if e.per_sample else f"at cycle {n}"
        why.append(f"detected {'never' if n is None else at}, bound {e.bound}")
    if e.stop is True and not (stopped or m.get("drive_reaction")):
        why.append("did not stop")
    if e.stop is True and e.detector == "controller" and not message:
        why.append("no one-line message")
    if e.names is not None and e.names not in (message or ""):
        why.append(f"the stop does not say '{e.names}'")
    if e.stop is False and stopped:
        why.append(f"stopped ({message}) where it should ride through")
    if m.get("stale_after_fault"):
        why.append(f"{m['stale_after_fault']} stale samples used within 50 cycles of the fault")
    if m.get("saturated_cycles"):
        why.append(f"{m['saturated_cycles']} cycles at rated torque")
    reacted = m.get("controller_stop_after") is not None or m.get("drive_reaction") is not None
    if e.drive_alive and reacted and (m.get("torque_zero_after_ms") is None or m.get("torque_after_zero")):
        why.append(f"drive torque not held at 0 after the reaction (up to {m.get('torque_after_zero')} N m)")
    if not e.drive_alive and (m.get("last_command") or 0.0) != 0.0:
        why.append(f"last command {m['last_command']:+.3f} N m, not 0")
    if not m.get("records_ok"):
        why.append("records incomplete")
    if m.get("survivors"):
        why.append("orphans: " + "; ".join(m["survivors"]))
    return why
