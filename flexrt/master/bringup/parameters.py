"""What bring-up writes to the drive in pre-operational after the PDOs, and the CST mode confirmed.

- :func:`write_timing`: 0x1006 (SYNC period [us]) and 0x60C2 (interpolation time period: value x 10^index s, the
  drive's own index kept where it can express the period), each where the drive has it;
- :func:`write_heartbeats`: 0x1017 (required: the loop watches the drive's heartbeat) and the consumer 0x1016 on
  the master (a sub already watching the master, else a free one, else sub 1), where the drive has it;
- :func:`write_options`: 0x6007, 0x605A from the config, 0x6087 torque slope, 0x6072 max torque, each where present;
- :func:`write_extra`: ``drive.sdo``, in order, typed by the EDS (without a file: ``size`` / ``signed``), after
  all of the above (the user's writes win);
- :func:`set_mode_cst`: 0x6060 = 10, then 0x6061 polled until it confirms 10, within a timeout.
"""

from __future__ import annotations

import struct
import time

from canopen.sdo import SdoAbortedError

from flexrt.config import RunConfig
from flexrt.master.bringup.drivechecks import NEEDED_402
from flexrt.master.bringup.sdoaccess import DriveSdo, abort_text, fits
from flexrt.protocol import cia301
from flexrt.protocol import cia402 as c

POLL = 0.01  # [s] between reads of 0x6061
VALUE_ABORTS = (cia301.ABORT_VALUE_RANGE, cia301.ABORT_VALUE_HIGH, cia301.ABORT_VALUE_LOW)


def write_extra(sdo: DriveSdo, cfg: RunConfig) -> None:
    """``drive.sdo``: each value into its object, typed by the drive's EDS, else by its ``size`` and ``signed``."""
    for i, w in enumerate(cfg.drive.sdo):
        key = f"drive.sdo[{i}]"
        name = f"{key} write {w.object}"
        ref = w.object
        if sdo.dictionary.from_file:
            var = sdo.require(name, ref.index, ref.sub, f"{key} names an object the drive does not have")
            if w.size is not None and len(var) != 8 * w.size:
                raise sdo.fail(name, f"{ref} has {len(var) // 8} bytes in the drive's EDS, {key}.size is {w.size}")
            sdo.write_var(name, var, w.value)
            continue
        if w.size is None:
            raise sdo.fail(name, f"no EDS types {ref}: give {key}.size (1, 2 or 4) and {key}.signed")
        fmt = "<" + cia301.DT_FORMATS[cia301.integer_type(w.size, w.signed)]
        with sdo.step(name):
            data = struct.pack(fmt, w.value)
        sdo.download(name, ref.index, ref.sub, data)


def write_timing(sdo: DriveSdo, cfg: RunConfig) -> None:
    """0x1006 = the period [us] and 0x60C2 = the period, where the drive has them."""
    period_us = round(cfg.period * 1e6)
    var = sdo.optional("write 0x1006 SYNC period", cia301.OD_SYNC_PERIOD, 0, "communication cycle period")
    if var is not None:
        sdo.write_var("write 0x1006 SYNC period", var, period_us)
    name = "write 0x60C2 interpolation time period"
    value_var = sdo.optional(name, c.OD_INTERPOLATION_PERIOD, c.INTERPOLATION_VALUE_SUB, "interpolation time period")
    if value_var is None:
        return
    index_var = sdo.find(name, c.OD_INTERPOLATION_PERIOD, c.INTERPOLATION_INDEX_SUB)
    current = sdo.read_var(name, index_var) if index_var is not None else None
    fit = (c.interpolation_period(cfg.period, current) if current is not None else None) or \
        c.interpolation_period(cfg.period)
    if fit is None:
        sdo.note(f"0x60C2 interpolation time period: {period_us} us is no value x 10^index s with a value of "
                 "1..255: not written")
        return
    value, index = fit
    if index != current:
        if index_var is None:
            raise sdo.fail(name, f"0x60C2:2 is not on the drive: the period {period_us} us needs index {index}")
        sdo.write_var(name, index_var, index)
    sdo.write_var(name, value_var, value)


def write_heartbeats(sdo: DriveSdo, cfg: RunConfig, master_id: int) -> int | None:
    """0x1017 = ``drive.heartbeat_ms``; a 0x1016 entry watching the master; returns its sub (None: no 0x1016)."""
    d = cfg.drive
    sdo.write("write 0x1017 producer heartbeat", cia301.OD_PRODUCER_HEARTBEAT, 0, cfg.wall_ms(d.heartbeat_ms),
              "producer heartbeat time", "the control loop watches the drive's heartbeat")
    name = "write 0x1016 consumer heartbeat"
    if sdo.optional(name, cia301.OD_CONSUMER_HEARTBEAT, 1, "consumer heartbeat time",
                    "the drive does not watch the master's heartbeat (its own SYNC / RPDO timeouts are its only "
                    "watch on the master)") is None:
        return None
    sub = consumer_sub(sdo, master_id)
    entry = cia301.consumer_heartbeat(master_id, cfg.wall_ms(d.heartbeat_timeout_ms))
    var = sdo.require(name, cia301.OD_CONSUMER_HEARTBEAT, sub)
    # CiA 301: an UNSIGNED32, node id in bits 16-23. A file limit below 0x10000 (Elmo Gold's DCF: 65535) forbids
    # every entry that names a node, so it is taken for the vendor tool's artefact: written anyway, the drive decides
    # (docs/design.md, "The consumer heartbeat against a file's limit")
    beyond = "" if fits(var, entry) else f"its EDS allows 0x1016:{sub} at most {var.max}, "
    refused = None
    if var.data_type != cia301.DT_UNSIGNED32:
        refused = f"0x1016:{sub} is not an UNSIGNED32 in its EDS (data type 0x{var.data_type:04X})"
    else:
        with sdo.step(name):
            try:
                sdo.node.sdo.download(cia301.OD_CONSUMER_HEARTBEAT, sub, entry.to_bytes(4, "little"))
            except SdoAbortedError as e:
                if e.code not in VALUE_ABORTS:
                    raise
                refused = f"{beyond}it refuses 0x1016:{sub} = 0x{entry:08X} (SDO abort {abort_text(e.code)})"
    if refused is not None:
        sdo.note(f"0x1016 consumer heartbeat not armed: {refused}, so the drive cannot watch the master's "
                 f"heartbeat (node {master_id}); its own SYNC / RPDO timeouts are its only watch on the master")
        return None
    if beyond:
        sdo.note(f"0x1016 consumer heartbeat: {beyond}below any entry naming a node (CiA 301: node id in bits 16-23): "
                 f"written anyway, and the drive took 0x{entry:08X}")
    return sub


def consumer_sub(sdo: DriveSdo, master_id: int) -> int:
    """The 0x1016 sub for the master: one already watching it, else the first unused one, else sub 1."""
    name = "read 0x1016 consumer heartbeat"
    subs = sdo.dictionary.subs(cia301.OD_CONSUMER_HEARTBEAT)
    if not subs:  # learnt over SDO: sub 0 says how many
        subs = list(range(1, sdo.read(name, cia301.OD_CONSUMER_HEARTBEAT, 0) + 1)) or [1]
    values = {s: sdo.read(name, cia301.OD_CONSUMER_HEARTBEAT, s) for s in subs}
    for s, v in values.items():
        if (v >> 16) & 0xFF == master_id:
            return s
    return next((s for s, v in values.items() if (v >> 16) & 0xFF == 0 or v & 0xFFFF == 0), subs[0])


def write_options(sdo: DriveSdo, cfg: RunConfig) -> None:
    """0x6007, 0x605A (config), 0x6087, 0x6072 where present; each absent one is a note."""
    d = cfg.drive
    for index, value, what, consequence in (
            (c.OD_ABORT_CONNECTION, d.abort_connection_option, "abort connection option code",
             "its own reaction to a lost connection applies"),
            (c.OD_QUICK_STOP_OPTION, d.quick_stop_option, "quick stop option code", "its own quick stop applies"),
            (c.OD_TORQUE_SLOPE, d.torque_slope_permille_s, "torque slope", "its own quick-stop ramp applies"),
            (c.OD_MAX_TORQUE, d.max_torque_permille, "max torque", "its own torque limit applies")):
        name = f"write 0x{index:04X} {what}"
        var = sdo.optional(name, index, 0, what, f"not written, {consequence}")
        if var is not None:
            sdo.write_var(name, var, value)


def set_mode_cst(sdo: DriveSdo, timeout: float) -> None:
    """0x6060 = 10; 0x6061 read until it is 10 (a drive may switch later), ``timeout`` [s] at most."""
    sdo.write("write 0x6060 mode CST", c.OD_MODES, 0, c.MODE_CST, "modes of operation", NEEDED_402)
    name = "read 0x6061 mode display"
    end = time.monotonic() + timeout
    while True:
        mode = sdo.read(name, c.OD_MODES_DISPLAY, 0, "modes of operation display", NEEDED_402)
        if mode == c.MODE_CST:
            return
        if time.monotonic() >= end:
            raise sdo.fail(name, f"mode {mode} {timeout:g} s after 0x6060 = {c.MODE_CST}, expected {c.MODE_CST} "
                           "(cyclic synchronous torque): the drive did not switch")
        time.sleep(POLL)
